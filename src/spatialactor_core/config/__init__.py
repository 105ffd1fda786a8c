"""Configuration models and the registry-file resolver."""

from .base import (
    SLOTS,
    ActionHeadConfig,
    ComponentConfig,
    DepthExpertConfig,
    FrozenModel,
    FusionConfig,
    GeometryEncoderConfig,
    ModelConfig,
    PipelineConfig,
    PositionEncodingConfig,
    SemanticEncoderConfig,
    Slot,
    WeightsRef,
    config_hash,
)
from .experiment import DataConfig, EvalConfig, ExperimentConfig, NoiseLevel, TrainConfig

__all__ = [
    "SLOTS",
    "ActionHeadConfig",
    "ComponentConfig",
    "DataConfig",
    "DepthExpertConfig",
    "EvalConfig",
    "ExperimentConfig",
    "FrozenModel",
    "FusionConfig",
    "GeometryEncoderConfig",
    "ModelConfig",
    "NoiseLevel",
    "PipelineConfig",
    "PositionEncodingConfig",
    "SemanticEncoderConfig",
    "Slot",
    "TrainConfig",
    "WeightsRef",
    "config_hash",
]
