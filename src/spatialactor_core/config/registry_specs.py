"""The schema of ``registry.yaml``: entries, presets, tables (with the paper's claims) and scales.

Frozen pydantic models, like every other config: an unknown or mistyped key is an error, which
:class:`~spatialactor_core.config.registry_file.RegistryFile` reports with the file and line of
the item it belongs to. The sections an entry or preset merges into a config (``pipeline``,
``override``, ``model``, ``data``, ...) stay raw mappings here: they are validated once merged,
as an :class:`~spatialactor_core.config.experiment.ExperimentConfig`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, NonNegativeInt, PositiveInt, model_validator

from .base import FrozenModel
from .experiment import NoiseLevel

__all__ = ["ClaimSpec", "EntrySpec", "PaperRef", "PresetSpec", "RegistryDocument", "ScaleSpec", "TableSpec"]


def _none_is_empty(value: Any) -> Any:
    return {} if value is None else value  # `key:` with nothing after it in YAML


Section = Annotated[dict[str, Any], BeforeValidator(_none_is_empty)]
"""A raw mapping, validated once merged into a config."""


class PaperRef(FrozenModel):
    """The paper table and row an entry reproduces."""

    table: str
    row: str


class EntrySpec(FrozenModel):
    """One named configuration: a root (``pipeline``) or a child of ``base``."""

    description: str | None = None
    paper: PaperRef | None = Field(None, description="The paper table and row the entry reproduces.")
    base: str | None = Field(None, description="The entry this one inherits (single inheritance).")
    pipeline: Section | None = Field(None, description="The six slots and `model`, for a root entry.")
    override: Section | None = Field(None, description="Per slot, `model`, data/train/eval: deep-merged; a changed kind replaces the slot.")
    ablate: tuple[str, ...] = Field((), description="Ablation toggles applied after the base's, in order.")
    data: Section | None = None
    train: Section | None = None
    eval: Section | None = None
    replace: bool = Field(False, description="Replace an entry of the same name in the registry this one extends.")

    @model_validator(mode="after")
    def _root_or_child(self) -> EntrySpec:
        if (self.base is None) == (self.pipeline is None):
            raise ValueError("needs exactly one of 'base' or 'pipeline'")
        return self


class PresetSpec(FrozenModel):
    """Sizes applied to an entry after its toggles: per kind, the model, data, train and eval."""

    base: str | None = Field(None, description="The preset this one refines (applied first).")
    model: Section = {}
    kinds: Annotated[dict[str, Section], BeforeValidator(_none_is_empty)] = Field(
        {}, description="Settings per kind, merged into every slot of that kind."
    )
    unlisted_kinds: Literal["keep", "tiny"] = Field(
        "keep", description="'keep': kinds `kinds` does not list stay as written; 'tiny': they take what their tiny() sets."
    )
    data: Section = {}
    train: Section = {}
    eval: Section = {}
    replace: bool = False


class ClaimSpec(FrozenModel):
    """A claim of the paper: row ``better`` beats row ``than`` at evaluation noise ``noise``."""

    text: str
    better: str
    than: str
    noise: NoiseLevel = "none"


class TableSpec(FrozenModel):
    """A paper table that ``spatialactor reproduce`` runs: its rows, noise levels and claims."""

    paper: str | None = None
    rows: tuple[str, ...] = Field((), description="Registry entries, one per row.")
    eval_noise: tuple[NoiseLevel, ...] = Field(("none",), min_length=1, description="Evaluation noise levels (columns).")
    train_noise: Literal["none", "matched"] = Field(
        "none", description="'none': clean-trained runs evaluated at every level; 'matched': one run per level, trained under it."
    )
    set: tuple[str, ...] = Field((), description="`--set` assignments after the scale's, for the rows and the runs they start from.")
    row_set: tuple[str, ...] = Field((), description="`--set` assignments applied last, to the rows only.")
    scale_sets: dict[str, dict[str, tuple[str, ...]]] = Field(
        {}, description="Per scale, per row: `--set` assignments applied after `row_set`, for a row whose own setting "
        "the scale's `set` overwrites (the data-scaling rows' demos per task).",
    )
    paper_numbers: dict[str, tuple[float, ...]] = Field({}, description="The paper's numbers per row, one per column.")
    claims: tuple[ClaimSpec, ...] = ()
    replace: bool = False

    @model_validator(mode="after")
    def _claims_compare_rows(self) -> TableSpec:
        for scale, rows in self.scale_sets.items():
            for row in rows:
                if row not in self.rows:
                    raise ValueError(f"scale_sets.{scale}: {row!r} is not a row of the table ({', '.join(self.rows)})")
        for i, claim in enumerate(self.claims):
            for key in ("better", "than"):
                if getattr(claim, key) not in self.rows:
                    raise ValueError(f"claims[{i}]: {key}={getattr(claim, key)!r} is not a row of the table "
                                     f"({', '.join(self.rows)})")  # fmt: skip
            if claim.noise not in self.eval_noise:
                raise ValueError(f"claims[{i}]: noise={claim.noise!r} is not evaluated (eval_noise: {list(self.eval_noise)})")
        return self


class ScaleSpec(FrozenModel):
    """A budget: the preset, demonstrations, seeds and settings every row of a table gets."""

    preset: str = "paper"
    demos_per_variation: PositiveInt | None = Field(None, description="Default: a quarter of the most demos a row trains on.")
    min_demos_per_task: PositiveInt | None = Field(
        None, description="Training demos per task at least (more per variation for tasks with few variations)."
    )
    seeds: tuple[int, ...] | None = Field(None, description="Train every row once per seed; None: once.")
    heldout_per_variation: NonNegativeInt = Field(0, description="Held-out demos of the eval suite for keyframe errors.")
    script: str | None = Field(None, description="The script that runs this scale's tables (shown in the report).")
    set: tuple[str, ...] = Field((), description="`--set` assignments applied to every row after the preset.")
    replace: bool = False


class RegistryDocument(FrozenModel):
    """A whole registry file."""

    schema_version: Literal[1] = Field(alias="schema")
    configs: Annotated[dict[str, EntrySpec], BeforeValidator(_none_is_empty)] = {}
    presets: Annotated[dict[str, PresetSpec], BeforeValidator(_none_is_empty)] = {}
    tables: Annotated[dict[str, TableSpec], BeforeValidator(_none_is_empty)] = {}
    scales: Annotated[dict[str, ScaleSpec], BeforeValidator(_none_is_empty)] = {}
