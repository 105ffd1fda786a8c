"""The contracts of the six slots and the data types that cross them."""

from .depth import DepthExpert
from .fusion import FusionGate
from .geometry import GeometryEncoder
from .head import ActionHead, HeadOutput
from .posenc import PositionEncoding, RotaryTables
from .semantic import SemanticEncoder
from .specs import FeatureSpec, Pyramid, check_pyramid
from .types import Action, ActionTarget, Observation

__all__ = [
    "Action",
    "ActionHead",
    "ActionTarget",
    "DepthExpert",
    "FeatureSpec",
    "FusionGate",
    "GeometryEncoder",
    "HeadOutput",
    "Observation",
    "PositionEncoding",
    "Pyramid",
    "RotaryTables",
    "SemanticEncoder",
    "check_pyramid",
]
