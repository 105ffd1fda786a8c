"""Experiment configs: what a registry entry names besides the network (data, training, evaluation)."""

from __future__ import annotations

from typing import Annotated, Any, Literal, no_type_check

from pydantic import Field, PositiveInt, SerializerFunctionWrapHandler, model_serializer, model_validator

from .base import FiniteFloat, FrozenModel, PipelineConfig

__all__ = ["DataConfig", "EvalConfig", "ExperimentConfig", "NoiseLevel", "TrainConfig"]

NoiseLevel = Literal["none", "light", "middle", "heavy"]


class DataConfig(FrozenModel):
    """Which demonstrations a run trains on."""

    suite: str = Field(
        "core",
        description="Task suite (or one task id) trained on: training takes its tasks from the dataset and "
        "refuses a dataset that lacks one; `reproduce` generates its demonstrations.",
    )
    tasks: tuple[str, ...] | None = Field(None, description="Subset of the suite's tasks; None: all.")
    demos_per_task: PositiveInt = Field(100, strict=True, description="Demonstrations per task used for training.")


class TrainConfig(FrozenModel):
    """Optimisation settings (LAMB, warm-up then cosine decay, SE(3) augmentation)."""

    steps: PositiveInt = Field(40_000, strict=True, description="Optimiser steps.")
    batch_size: PositiveInt = Field(192, strict=True, description="Global batch size.")
    lr: FiniteFloat = Field(2.4e-3, gt=0.0, description="Peak learning rate at `lr_reference_batch`.")
    lr_reference_batch: PositiveInt = Field(192, strict=True, description="Batch size `lr` refers to (linear scaling).")
    warmup_steps: int = Field(2000, ge=0, strict=True, description="Linear warm-up steps. At most `steps`.")
    weight_decay: FiniteFloat = Field(1e-4, ge=0.0, description="LAMB weight decay.")
    grad_clip: FiniteFloat = Field(10.0, gt=0.0, description="Global gradient-norm clip.")
    aug_translation: FiniteFloat = Field(0.125, ge=0.0, description="SE(3) aug: max |translation| per axis, m.")
    aug_yaw_deg: FiniteFloat = Field(45.0, ge=0.0, description="SE(3) aug: max |yaw| in degrees.")
    aug_moves_tcp: bool = Field(
        False,
        description="SE(3) aug also moves the proprio's TCP pose with the scene (joint positions stay as recorded).",
    )
    noise: NoiseLevel = Field("none", description="Training-time point-cloud noise level.")
    seed: int = Field(0, strict=True, description="Seed for init, sampling and augmentation.")
    checkpoint_every: PositiveInt = Field(500, strict=True, description="Steps between checkpoints.")
    amp: bool = Field(True, description="Mixed precision on a GPU (ignored on the CPU).")
    init_from: str | None = Field(
        None,
        description="Fine-tune: start from these policy weights (fresh optimizer and schedule). A checkpoint, "
        "a run directory, or `entry:NAME`: the run of registry entry NAME at the same preset and budget, "
        "trained first when it does not exist yet.",
    )

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        if self.warmup_steps > self.steps:
            raise ValueError(f"warmup_steps={self.warmup_steps} exceeds steps={self.steps}: the learning rate "
                             f"would never reach lr")  # fmt: skip
        return self

    @model_serializer(mode="wrap")
    @no_type_check  # pydantic's handler type is a protocol no runtime check can test
    def _omit_unset_init(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # `init_from` is left out while unset, so configs without it keep the hash (and run
        # directory) they had before the field existed.
        data = handler(self)
        if data.get("init_from") is None:
            data.pop("init_from", None)
        return data


class EvalConfig(FrozenModel):
    """Evaluation protocol."""

    suite: str = Field("core", description="Task suite evaluated.")
    episodes: PositiveInt = Field(25, strict=True, description="Episodes per task and seed.")
    seeds: tuple[Annotated[int, Field(strict=True)], ...] = Field((0, 1, 2), description="Evaluation seeds.")
    noise: NoiseLevel = Field("none", description="Evaluation-time point-cloud noise level.")
    max_keyframes: PositiveInt = Field(25, strict=True, description="Keyframe steps per episode.")
    exact: bool = Field(
        True, strict=True,
        description="Rebuild the scene at every reset: an episode depends on its task, seed and index alone, "
                    "so a resumed evaluation equals an uninterrupted one (~0.2 s per episode).",
    )


class ExperimentConfig(FrozenModel):
    """A resolved registry entry: the network plus data, training and evaluation settings."""

    pipeline: PipelineConfig
    data: DataConfig = DataConfig()
    train: TrainConfig = TrainConfig()
    eval: EvalConfig = EvalConfig()
