"""Hostile input and faults (#13) that need no simulator: damaged dataset files, a resumed run's
metrics, output that must stay in its directory, bad devices, tracking URIs and output
directories, plugins whose hooks raise, unsafe pickled weights, quickstart's argument checks and
``eval --noise none`` against ``ablate --noise none``. Each feeds the fault and checks the
one-line error (or the behaviour)."""

from __future__ import annotations

import json
import os
import sqlite3
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from spatialactor_core import Catalog, ConfigError, PluginError, WeightsError
from spatialactor_core.cli import main
from spatialactor_core.data.dataset import DatasetError, KeyframeDataset

from ..training.synthetic import toy_catalog, write_dataset
from .fakeplugin import GOOD_PLUGIN, make_distribution


def one_line(text: str) -> str:
    text = text.strip()
    assert text and "\n" not in text and "Traceback" not in text, text
    return text


@pytest.fixture
def read_only(monkeypatch):
    """``read_only(path)`` makes directory ``path`` unwritable: by its mode, or, for root (whom modes
    do not stop), by making the write probe of :mod:`spatialactor_core.outdirs` fail there."""
    import spatialactor_core.outdirs as outdirs

    made: list[Path] = []
    probe = outdirs._writable

    def fake(directory: Path):
        if any(Path(directory).resolve() == p.resolve() for p in made):
            return PermissionError(13, "Permission denied")
        return probe(directory)

    def read_only(path: Path) -> Path:
        path.mkdir(parents=True, exist_ok=True)
        path.chmod(0o555)
        made.append(path)
        if os.geteuid() == 0:
            monkeypatch.setattr(outdirs, "_writable", fake)
        return path

    yield read_only
    for path in made:
        path.chmod(0o755)


# -- datasets ------------------------------------------------------------------------------------


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])


def _drop_dataset(path: Path, name: str) -> None:
    with h5py.File(path, "a") as f:
        del f[name]


def _lengthen(path: Path, name: str) -> None:
    with h5py.File(path, "a") as f:
        data = f[name][()]
        del f[name]
        f.create_dataset(name, data=np.concatenate([data, data[:1]]))


DAMAGE = {
    "h5 zero bytes": ("keyframes.h5", lambda p: p.write_bytes(b""), "keyframes.h5 is truncated or corrupt"),
    "h5 truncated": ("keyframes.h5", _truncate, "keyframes.h5 is truncated or corrupt"),
    "h5 garbage": ("keyframes.h5", lambda p: p.write_bytes(b"not an hdf5 file" * 64), "keyframes.h5 is truncated or corrupt"),
    "h5 lacks a dataset": ("keyframes.h5", lambda p: _drop_dataset(p, "proprio"), "keyframes.h5 lacks the dataset(s) proprio"),
    "h5 lengths disagree": ("keyframes.h5", lambda p: _lengthen(p, "target_xyz"), "meta.json has 2 keyframes but keyframes.h5 has target_xyz 3"),
    "meta zero bytes": ("meta.json", lambda p: p.write_bytes(b""), "meta.json is corrupt or truncated"),
    "meta truncated": ("meta.json", _truncate, "meta.json is corrupt or truncated"),
    "meta lacks fields": ("meta.json", lambda p: p.write_text(json.dumps({"task": "SA-Synthetic-v1"})), "meta.json lacks num_keyframes"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_a_damaged_episode_is_named_when_the_dataset_opens(tmp_path, case):
    root = write_dataset(tmp_path / "demos", episodes=3)
    episode = sorted((root / "episodes").glob("*/*"))[1]  # not the first: every episode is checked
    name, damage, expected = DAMAGE[case]
    damage(episode / name)
    with pytest.raises(DatasetError) as exc:
        KeyframeDataset(root)
    message = one_line(str(exc.value))
    assert message.startswith(f"episode {episode}: ") and expected in message
    assert "spatialactor demos" in message  # the way out


def test_a_damaged_dataset_is_refused_before_training_starts(tmp_path):
    root = write_dataset(tmp_path / "demos", episodes=2)
    episode = sorted((root / "episodes").glob("*/*"))[-1]
    (episode / "keyframes.h5").write_bytes(b"")
    cat = toy_catalog(tmp_path)
    with pytest.raises(DatasetError, match=f"episode {episode}: keyframes.h5"):
        from spatialactor_core.training.trainer import train

        train(cat, cat.resolve("toy"), data_dir=root, runs_dir=tmp_path / "runs", progress=False)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("content", [b"", b'{"format": 1, "seed0"', b"[1, 2]"])
def test_a_corrupt_manifest_is_named(tmp_path, content):
    root = write_dataset(tmp_path / "demos", episodes=1)
    (root / "manifest.json").write_bytes(content)
    with pytest.raises(DatasetError) as exc:
        KeyframeDataset(root)
    assert one_line(str(exc.value)).startswith(str(root / "manifest.json"))


def test_a_chunk_damaged_after_opening_is_named_not_a_traceback(tmp_path):
    root = write_dataset(tmp_path / "demos", episodes=1)
    ds = KeyframeDataset(root, in_memory=False)
    path = next(root.glob("episodes/*/*/keyframes.h5"))
    raw = bytearray(path.read_bytes())
    with h5py.File(path, "r") as f:
        offset = f["rgb"].id.get_chunk_info(0).byte_offset  # the first compressed rgb chunk
    raw[offset : offset + 64] = b"\xff" * 64
    path.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match=f"episode {path.parent}: keyframes.h5 is truncated or corrupt"):
        ds[0]


# -- tracking ------------------------------------------------------------------------------------


def test_a_resumed_run_logs_each_step_once(tmp_path):
    """Killed at step 4 with the last checkpoint at step 3: the resumed run re-runs step 4, which
    must not be logged a second time (7 rows for 6 steps before)."""
    from spatialactor_core.training.trainer import train

    data = write_dataset(tmp_path / "demos")
    cat = toy_catalog(tmp_path)

    def kill_at_4(step, record):
        if step == 4:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "runs", progress=False, on_step=kill_at_4)
    result = train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "runs", progress=False, resume=True)
    db = sqlite3.connect(tmp_path / "runs" / "mlflow.db")
    steps = [s for (s,) in db.execute("select step from metrics where key = 'train/total' and run_uuid = ? order by step",
                                      (result.mlflow_run_id,))]  # fmt: skip
    assert steps == [1, 2, 3, 4, 5, 6]
    per_step = db.execute("select count(distinct key) from metrics where run_uuid = ? group by step",
                          (result.mlflow_run_id,)).fetchall()  # fmt: skip
    assert len({n for (n,) in per_step}) == 1  # every step has every metric: logged in one batch


def test_artifacts_stay_under_the_tracking_directory(tmp_path, monkeypatch):
    """quickstart --out DIR: the store is DIR/runs/mlflow.db, and its artifacts must not go to
    ./mlruns of the working directory."""
    from spatialactor_core.tracking import Tracker, default_tracking_uri

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    runs = tmp_path / "out" / "runs"
    tracker = Tracker(experiment="spatialactor", run_name="t", tracking_uri=default_tracking_uri(runs), tags={})
    (tmp_path / "results.md").write_text("| table |\n")
    tracker.log_artifact(tmp_path / "results.md")
    tracker.log_dict({"a": 1}, "config.json")
    tracker.finish()
    assert list(cwd.iterdir()) == []
    found = sorted(p.name for p in (runs / "mlartifacts").rglob("*") if p.is_file())
    assert found == ["config.json", "results.md"]


def test_a_run_directory_moved_from_another_store_logs_to_a_new_run(tmp_path):
    """A finished run copied from another runs directory names an mlflow run this store lacks: its
    evaluation logs to a new run, with a warning, instead of failing after the work is done."""
    import sqlite3

    from spatialactor_core.tracking import Tracker, default_tracking_uri

    uri = default_tracking_uri(tmp_path / "runs")
    Tracker(experiment="spatialactor", run_name="here", tracking_uri=uri, tags={})  # the store exists
    with pytest.warns(UserWarning, match=r"mlflow run 26f70b3f \(run 'moved'\) is not in .*; logging to a new run"):
        tracker = Tracker(experiment="spatialactor", run_name="moved", tracking_uri=uri, tags={}, run_id="26f70b3f")
    assert tracker.run_id != "26f70b3f"
    tracker.log_metrics({"eval/success_none": 0.5}, 1000)
    db = sqlite3.connect(tmp_path / "runs" / "mlflow.db")
    assert db.execute("select value from metrics where run_uuid = ?", (tracker.run_id,)).fetchall() == [(0.5,)]


@pytest.mark.parametrize("uri", ["foo://bar", "not-a-store"])
def test_a_bad_tracking_uri_is_one_line_error_before_training(tmp_path, monkeypatch, uri):
    from spatialactor_core.tracking import check_tracking_uri

    monkeypatch.chdir(tmp_path)  # a relative store would land in the working directory
    from spatialactor_core.training.trainer import train

    with pytest.raises(ConfigError) as exc:
        check_tracking_uri(uri)
    assert one_line(str(exc.value)).startswith(f"mlflow tracking URI {uri!r} is unusable")
    data = write_dataset(tmp_path / "demos", episodes=1)
    cat = toy_catalog(tmp_path)
    with pytest.raises(ConfigError, match=f"mlflow tracking URI {uri!r} is unusable"):
        train(cat, cat.resolve("toy"), data_dir=data, runs_dir=tmp_path / "runs", progress=False, tracking_uri=uri)
    assert not list((tmp_path / "runs").rglob("step-*"))  # nothing trained


# -- devices and output directories --------------------------------------------------------------


def test_unknown_device_and_a_missing_gpu_are_one_line_errors(monkeypatch, tmp_path, capsys):
    from spatialactor_core.devices import resolve_device

    with pytest.raises(ConfigError, match=r"--device 'gpu0' is not a torch device; use one of cpu, cuda"):
        resolve_device("gpu0")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.raises(ConfigError, match=r"--device 'cuda': no CUDA GPU is available on this machine .*use --device cpu"):
        resolve_device("cuda")
    data = write_dataset(tmp_path / "demos", episodes=1)
    assert main(["train", "spatialactor", "--preset", "tiny", "--data", str(data), "--runs", str(tmp_path / "runs"),
                 "--device", "cuda:0"]) == 2  # fmt: skip
    assert one_line(capsys.readouterr().err).startswith("error: --device 'cuda:0': no CUDA GPU")
    assert not (tmp_path / "runs").exists()


def test_output_directory_checks(tmp_path, read_only):
    from spatialactor_core.outdirs import check_output_dir

    file = tmp_path / "a-file"
    file.write_text("x")
    with pytest.raises(ConfigError, match=f"--out {file} is a file, not a directory"):
        check_output_dir(file, "--out")
    with pytest.raises(ConfigError, match=f"is a file, not a directory \\({file} is a file\\)"):
        check_output_dir(file / "sub", "--out")
    locked = read_only(tmp_path / "locked")
    with pytest.raises(ConfigError, match=f"--out {locked / 'new'}: directory {locked} is not writable"):
        check_output_dir(locked / "new", "--out")
    assert check_output_dir(tmp_path / "fresh" / "dir", "--out") == tmp_path / "fresh" / "dir"
    assert not (tmp_path / "fresh").exists()  # checked, not created


def _sim_parser():
    import argparse

    from spatialactor_core.sim.cli import spatialactor_add_commands

    p = argparse.ArgumentParser(prog="spatialactor")
    spatialactor_add_commands(subparsers=p.add_subparsers(dest="cmd"))
    return p


def test_eval_out_naming_a_file_and_without_out(tmp_path, capsys):
    file = tmp_path / "results.txt"
    file.write_text("x")
    args = _sim_parser().parse_args(["eval", "--policy", "oracle", "--suite", "smoke", "--out", str(file)])
    assert args.func(args) == 2
    assert one_line(capsys.readouterr().err) == f"error: --out {file} is a file, not a directory; give a directory"
    args = _sim_parser().parse_args(["eval", "--policy", "random", "--suite", "smoke"])
    assert args.func(args) == 2
    assert one_line(capsys.readouterr().err).startswith("error: --out is required with --policy random")


def test_eval_writes_a_checkpoint_evaluation_under_its_run_directory():
    from spatialactor_core.sim.cli import default_eval_dir

    run = Path("runs/spatialactor-abc-d123")
    assert default_eval_dir(run / "checkpoints" / "step-0000600", "smoke", None, None) == run / "eval" / "step-0000600-smoke-none"
    assert default_eval_dir(Path("weights/ckpt"), "core", "heavy", "mo_size") == Path("weights/ckpt/eval/core-heavy-mo_size")


def test_read_only_outputs_are_refused_before_any_work(tmp_path, read_only, capsys):
    from spatialactor_core.training.trainer import train

    locked = read_only(tmp_path / "locked")
    args = _sim_parser().parse_args(["demos", "--suite", "smoke", "--per-variation", "1", "--out", str(locked / "d")])
    assert args.func(args) == 2
    assert one_line(capsys.readouterr().err) == f"error: --out {locked / 'd'}: directory {locked} is not writable (Permission denied)"
    data = write_dataset(tmp_path / "demos", episodes=1)
    cat = toy_catalog(tmp_path)
    with pytest.raises(ConfigError, match=f"runs directory {locked / 'runs'}: directory {locked} is not writable"):
        train(cat, cat.resolve("toy"), data_dir=data, runs_dir=locked / "runs", progress=False)


# -- quickstart ----------------------------------------------------------------------------------


@pytest.fixture
def no_demos(monkeypatch):
    """Generating a demo fails the test: the quickstart must refuse its arguments first."""
    import spatialactor_core.sim.demos as demos

    def generate_demos(*args, **kwargs):
        raise AssertionError("demos were generated before the arguments were checked")

    monkeypatch.setattr(demos, "generate_demos", generate_demos)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--steps", "0"], "error: quickstart: --steps must be >= 1, got 0"),
        (["--per-variation", "-1"], "error: quickstart: --per-variation must be >= 1, got -1"),
        (["--suite", "nope"], "error: quickstart: unknown suite 'nope'"),
        (["--out", "{file}"], "error: quickstart --out {file} is a file, not a directory"),
    ],
)
def test_quickstart_checks_its_arguments_before_generating_demos(tmp_path, no_demos, capsys, extra, message):
    file = tmp_path / "file"
    file.write_text("x")
    argv = ["quickstart", "--out", str(tmp_path / "qs"), *[a.format(file=file) for a in extra]]
    assert main(argv) == 2
    assert one_line(capsys.readouterr().err).startswith(message.format(file=file))
    assert not (tmp_path / "qs").exists()


def test_quickstart_set_names_the_unknown_field_before_generating_demos(tmp_path, no_demos, capsys):
    assert main(["quickstart", "--out", str(tmp_path / "qs"), "--set", "model.nope=1"]) == 2
    err = one_line(capsys.readouterr().err)
    assert err.startswith("error: ") and "pipeline.model.nope: unknown field" in err
    assert not (tmp_path / "qs").exists()


def test_quickstart_image_size_the_tokens_cannot_tile_is_refused_before_generating_demos(tmp_path, no_demos, capsys):
    assert main(["quickstart", "--out", str(tmp_path / "qs"), "--image-size", "100"]) == 2
    err = one_line(capsys.readouterr().err)
    assert err.startswith("error: ") and "image_size=100 is not divisible by token_stride=8" in err
    assert not (tmp_path / "qs").exists()


# -- plugins -------------------------------------------------------------------------------------

RAISING_REGISTER = GOOD_PLUGIN.replace(
    "    registry.add(EchoFusionConfig, build=build, tiny=EchoFusionConfig)\n",
    "    registry.add(EchoFusionConfig, build=build, tiny=EchoFusionConfig)\n    raise RuntimeError('the weights server is down')\n",
)
RAISING_COMMANDS = GOOD_PLUGIN + '''

@hookimpl
def spatialactor_add_commands(subparsers):
    raise KeyError("no such command table")
'''


@pytest.fixture
def install(tmp_path, monkeypatch):
    def install(source: str) -> None:
        monkeypatch.syspath_prepend(str(make_distribution(tmp_path / "raising", "sa-raising", "sa_raising", source)))
        monkeypatch.delitem(sys.modules, "sa_raising", raising=False)

    return install


def test_a_plugin_whose_register_hook_raises_is_isolated_and_named(install, capsys):
    install(RAISING_REGISTER)
    cat = Catalog.discover()
    assert len(cat.report.failed) == 1
    err = cat.report.failed[0]
    assert err.plugin == "sa_raising" and err.distribution == "sa-raising"
    assert str(err).startswith("plugin 'sa_raising' (distribution sa-raising 0.1) failed in "
                               "spatialactor_register_components: RuntimeError: the weights server is down")  # fmt: skip
    assert "echo_fusion" not in cat.components.kinds("fusion")  # what it registered before raising is undone
    assert "nothing" not in cat.ablations.names()  # and its other hooks are not called
    assert "sa_raising" not in {i.name for i in cat.report.loaded}
    assert "sgm_gate" in cat.components.kinds("fusion")  # the others load
    with pytest.raises(PluginError, match="sa_raising"):
        Catalog.discover(strict=True)
    assert main(["plugins"]) == 1
    out = capsys.readouterr().out
    assert "FAILED: plugin 'sa_raising' (distribution sa-raising 0.1) failed in spatialactor_register_components" in out
    assert "sgm_gate [builtins]" in out


def test_a_plugin_whose_command_hook_raises_loses_only_its_commands(install, capsys):
    install(RAISING_COMMANDS)
    assert main(["plugins"]) == 1
    captured = capsys.readouterr()
    assert "FAILED: plugin 'sa_raising' failed in spatialactor_add_commands: KeyError" in captured.out
    assert "echo_fusion [sa_raising]" in captured.out  # its kinds still load
    assert "warning: plugin 'sa_raising' failed in spatialactor_add_commands" in captured.err


# -- unsafe pickled weights ----------------------------------------------------------------------


class _Payload:
    """Unpickling this calls os.makedirs(marker): the stand-in for a malicious checkpoint."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (os.makedirs, (self.marker,))


def _malicious_bin(directory: Path, marker: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    torch.save({"conv1.weight": torch.zeros(1), "payload": _Payload(marker)}, directory / "pytorch_model.bin")
    return directory / "pytorch_model.bin"


def _assert_refused(message: str, file: Path, marker: Path) -> None:
    one_line(message)
    assert f"refused to load {file}" in message and "os.makedirs" in message
    assert "weights_only=True" in message and "safetensors" in message
    assert not marker.exists()  # nothing ran


def test_an_unsafe_timm_checkpoint_is_refused_naming_the_way_out(tmp_path):
    from spatialactor_builtins.config import DepthResNetConfig
    from spatialactor_builtins.geometry import timm_feature_resnet

    marker = tmp_path / "PWNED"
    file = _malicious_bin(tmp_path / "weights", marker)
    with pytest.raises(WeightsError) as exc:
        timm_feature_resnet(DepthResNetConfig.tiny(), 1, tmp_path / "weights", owner="geometry.depth_resnet")
    assert str(exc.value).startswith("geometry.depth_resnet: ")
    _assert_refused(str(exc.value), file, marker)


def test_an_unsafe_transformers_checkpoint_is_refused_naming_the_way_out(tmp_path):
    transformers = pytest.importorskip("transformers")
    from spatialactor_core.pretrained import from_pretrained_strict

    marker = tmp_path / "PWNED"
    weights = tmp_path / "dino"
    transformers.Dinov2Config(hidden_size=8, num_hidden_layers=1, num_attention_heads=1, intermediate_size=8,
                              image_size=14, patch_size=7).save_pretrained(weights)  # fmt: skip
    file = _malicious_bin(weights, marker)
    with pytest.raises(WeightsError) as exc:
        from_pretrained_strict(transformers.Dinov2Model, weights, owner="semantic.dino", expected="DINOv2 tiny")
    _assert_refused(str(exc.value), file, marker)


# -- eval --noise none and ablate --noise none ---------------------------------------------------


def test_eval_and_ablate_evaluate_a_checkpoint_alike(tmp_path, monkeypatch):
    """``eval --noise none`` used to be refused by argparse, evaluated on another device and with
    every plugin regardless of --no-plugin; both must now call the evaluation identically."""
    import spatialactor_core.sim.evaluate as evaluation
    from spatialactor_core.checkpoints import save_policy
    from spatialactor_core.experiments.runs import evaluate_run
    from spatialactor_core.policy_io import LearnedPolicy
    from spatialactor_core.pipeline import build_policy
    from spatialactor_core.testing import tiny_pipeline_config, tiny_registry

    calls: list[dict] = []

    def fake_evaluate(factory, suite, episodes=25, seeds=(0, 1, 2), noise=None, perturb=None, out_dir=None,
                      videos=0, **kwargs):  # fmt: skip
        calls.append(dict(suite=suite, episodes=episodes, seeds=list(seeds), noise=noise, perturb=perturb, **kwargs,
                          policy=factory()))  # fmt: skip
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "results.md").write_text("table\n")
        return {"mean": 0.0}

    module = build_policy(tiny_pipeline_config(), tiny_registry())
    ckpt = save_policy(module, tmp_path / "run" / "checkpoints" / "step-0000006")
    loads: list[tuple] = []

    def fake_load(cls, path, catalog=None, device=None):
        loads.append((Path(path), device, sorted(i.name for i in catalog.report.loaded) if catalog else None))
        return cls(module, device or "cpu")

    monkeypatch.setattr(evaluation, "evaluate", fake_evaluate)
    monkeypatch.setattr(LearnedPolicy, "load", classmethod(fake_load))
    cat = Catalog.discover()
    resolved = cat.resolve("spatialactor", preset="tiny", sets=["eval.suite=smoke", "eval.episodes=2", "eval.seeds=[0, 1]"])
    evaluate_run(cat, resolved, ckpt, tmp_path / "run", "none")
    assert main(["eval", "--policy", str(ckpt), "--suite", "smoke", "--episodes", "2", "--seeds", "0", "1",
                 "--noise", "none"]) == 0  # fmt: skip
    ablate, cli = calls
    for key in ("suite", "episodes", "seeds", "noise", "perturb", "max_keyframes", "camera_rig", "policy_id"):
        assert ablate[key] == cli[key], key
    assert ablate["noise"] is None
    assert loads[0][1:] == loads[1][1:]  # the same device and plugins
    assert (tmp_path / "run" / "eval" / "step-0000006-smoke-none" / "results.md").is_file()  # under the run, by default
