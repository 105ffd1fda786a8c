"""What a component builder receives besides its own config."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .config.base import ModelConfig, Slot, WeightsRef
from .interfaces.specs import FeatureSpec

__all__ = ["BuildContext"]


@dataclass(frozen=True)
class BuildContext:
    """Model-level settings, the feature specs of slots built so far, and the weights resolver.

    Slots are built in the order semantic, geometry, depth_expert, fusion, posenc, head, so a fusion
    gate finds ``specs["geometry"]`` and, if present, ``specs["depth_expert"]``.
    """

    model: ModelConfig
    specs: Mapping[Slot, Mapping[str, FeatureSpec]] = field(default_factory=dict)
    resolve_weights: Callable[[WeightsRef], Path] | None = None

    def weights_path(self, ref: WeightsRef | None, *, owner: str) -> Path | None:
        """The local directory of ``ref`` (None for random init).

        Raises:
            WeightsError: through the resolver, naming ``owner`` and where it looked.
        """
        if ref is None:
            return None
        if self.resolve_weights is None:
            from .errors import WeightsError

            raise WeightsError(f"{owner}: weights {ref.name!r} requested but no resolver is configured")
        return self.resolve_weights(ref)
