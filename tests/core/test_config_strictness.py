"""Config values that pydantic's lax mode would take silently: booleans as numbers, inf/NaN, a
warm-up longer than the run. `--set` values (parsed as YAML) of the right type still pass."""

from __future__ import annotations

import pytest

from spatialactor_core import ConfigError
from spatialactor_core.config.experiment import TrainConfig


@pytest.mark.parametrize(
    ("assignment", "needle"),
    [
        ("train.steps=true", "train.steps: Input should be a valid integer (got True)"),
        ("train.batch_size=false", "train.batch_size: Input should be a valid integer (got False)"),
        ("train.steps=100.5", "train.steps: Input should be a valid integer"),
        ("train.lr=.inf", "train.lr: Input should be a finite number (got inf)"),
        ("train.lr=.nan", "train.lr:"),
        ("train.lr=-1.0e-3", "train.lr: Input should be greater than 0"),
        ("train.lr=0", "train.lr: Input should be greater than 0"),
        ("train.lr=true", "train.lr: Value error, expected a number, got a boolean"),
        ("train.grad_clip=.inf", "train.grad_clip: Input should be a finite number"),
        ("train.warmup_steps=50000", "warmup_steps=50000 exceeds steps=40000"),
        ("model.width=true", "pipeline.model.width: Input should be a valid integer (got True)"),
        ("model.dropout=.nan", "pipeline.model.dropout:"),
        ("model.workspace_bounds=[[0, 0, 0], [1, 1, .inf]]", "pipeline.model.workspace_bounds.1.2: Input should be a finite number"),
        ("eval.seeds=[0, true]", "eval.seeds.1: Input should be a valid integer (got True)"),
        ("data.demos_per_task=true", "data.demos_per_task: Input should be a valid integer (got True)"),
    ],
)
def test_lax_values_are_refused_naming_the_field(catalog, assignment, needle):
    with pytest.raises(ConfigError) as exc:
        catalog.resolve("spatialactor", sets=[assignment])
    assert needle in str(exc.value) and "registry.yaml" in str(exc.value)


def test_set_values_of_the_right_type_still_parse(catalog):
    sets = ["train.lr=1e-3", "train.steps=3000", "train.warmup_steps=3000", "train.seed=-2", "model.dropout=0",
            "train.weight_decay=0", "eval.seeds=[4, 5]", "train.aug_yaw_deg=10"]  # fmt: skip
    cfg = catalog.resolve("spatialactor", sets=sets).config
    assert cfg.train.lr == 1e-3 and isinstance(cfg.train.lr, float)  # YAML 1.1 reads 1e-3 as a string
    assert (cfg.train.steps, cfg.train.warmup_steps, cfg.train.seed) == (3000, 3000, -2)
    assert cfg.pipeline.model.dropout == 0.0 and cfg.eval.seeds == (4, 5) and cfg.train.aug_yaw_deg == 10.0


def test_warmup_longer_than_the_run_is_refused():
    with pytest.raises(ValueError, match="warmup_steps=11 exceeds steps=10: the learning rate would never reach lr"):
        TrainConfig(steps=10, warmup_steps=11)
    assert TrainConfig(steps=10, warmup_steps=10).warmup_steps == 10


def test_every_scale_and_the_tiny_preset_keep_warmup_within_steps(catalog):
    for scale, spec in catalog.registry_file.scales.items():
        cfg = catalog.resolve("spatialactor", preset=spec.preset, sets=spec.set).config
        assert cfg.train.warmup_steps <= cfg.train.steps, scale


def test_a_boolean_in_the_registry_names_the_entry(catalog, tmp_path):
    from spatialactor_core import Catalog

    path = tmp_path / "registry.yaml"
    path.write_text((catalog.registry_file.path.read_text()) + "\n  flagged:\n    base: spatialactor\n"
                    "    paper: {table: t, row: r}\n    train: {steps: yes}\n")  # fmt: skip
    cat = Catalog(catalog.pm, catalog.report, registry_path=path)
    with pytest.raises(ConfigError, match=r"registry\.yaml:\d+: entry 'flagged': train\.steps: Input should be a valid integer"):
        cat.resolve("flagged")
