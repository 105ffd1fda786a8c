"""Depth pretraining of a depth expert's architecture from RGB to clean depth.

The model is transformers' ``DepthAnythingForDepthEstimation`` built from
:func:`~.model.depth_anything_config` ("v2", variant) with the *metric* depth head
(``sigmoid * max_depth``, as Depth-Anything-V2's metric checkpoints), or (``kind: zoedepth``)
``ZoeDepthForDepthEstimation`` from :func:`~.model.zoedepth_config` with its metric bins, so that
predictions are positive and the log losses of :mod:`.losses` apply. It is trained with
``si_log_loss + grad_weight * gradient_matching_loss`` on random crops (resized to ``input_size``,
a multiple of the patch) with horizontal flips, AdamW, linear warm-up and cosine decay.

Resuming: the batch of step ``t`` depends only on ``(seed, t)``, and ``train/state.safetensors``
(model and optimizer tensors; config, schedule, step, loss history and the optimizer's other
entries as JSON in its header, so that no pickle is ever loaded) is written atomically every
``checkpoint_seconds`` and on interruption (Ctrl-C or SIGTERM; a SIGKILL loses the steps since the
last save). A killed run
restarted with ``resume=True`` continues at the saved step and reaches the same weights as an
uninterrupted one. The final model is written with ``save_pretrained`` (``config.json`` + ``model.safetensors``): the directory is an expert
checkpoint of that kind (``weights: {name: ..., path: DIR}``).
"""

from __future__ import annotations

import json
import math
import os
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from jaxtyping import Float, UInt8
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file
from spatialactor_core.atomic import atomic_write, atomic_write_text
from spatialactor_core.errors import ConfigError, WeightsError
from spatialactor_core.seeds import step_seed
from spatialactor_core.checkpoints import flatten_optimizer, unflatten_optimizer
from torch import Tensor

from .config import TrainConfig
from .losses import depth_errors, depth_loss

__all__ = [
    "LEGACY_STATE_FILE",
    "STATE_FILE",
    "build_depth_model",
    "evaluate_depth",
    "predict_depth",
    "train_expert",
    "write_card",
]

STATE_FILE = "train/state.safetensors"
LEGACY_STATE_FILE = "train/state.pt"  # pickled by older versions: refused, never loaded


def build_depth_model(variant: str, max_depth: int = 10, kind: str = "depth_anything_v2") -> Any:
    """A randomly initialised full depth model of expert ``kind`` (:data:`~.model.PRETRAINABLE`),
    metric up to ``max_depth`` metres: ``DepthAnythingForDepthEstimation`` (v2 architecture, metric
    head ``sigmoid * max_depth``) or ``ZoeDepthForDepthEstimation`` (its metric bins, every bin
    configuration ending at ``max_depth``)."""
    from .model import CHECKPOINT_CLASSES, PRETRAINABLE

    expert = PRETRAINABLE[kind]
    cfg = expert.upstream_config(variant)
    if expert.model_type == "zoedepth":
        cfg.bin_configurations = [{**b, "max_depth": float(max_depth)} for b in cfg.bin_configurations]
    else:
        cfg.depth_estimation_type = "metric"
        cfg.max_depth = int(max_depth)
    return CHECKPOINT_CLASSES[expert.model_type](cfg)


def _normalise(rgb: Tensor, model_type: str = "depth_anything") -> Tensor:
    """Images in ``[0, 1]`` normalised as the expert whose checkpoints are of ``model_type`` expects."""
    from .model import PRETRAINABLE

    expert = next(e for e in PRETRAINABLE.values() if e.model_type == model_type)
    return (rgb - torch.tensor(expert.mean).view(1, 3, 1, 1)) / torch.tensor(expert.std).view(1, 3, 1, 1)


def predict_depth(
    model: Any, rgb: UInt8[Tensor, "N H W 3"], input_size: int, batch_size: int = 32
) -> Float[Tensor, "N H W"]:
    """Metric depth of images ``rgb`` (uint8, channels last) at their own resolution."""
    out = []
    model.eval()
    with torch.no_grad():
        for chunk in rgb.split(batch_size):
            x = chunk.permute(0, 3, 1, 2).float().div(255.0)  # (n, 3, H, W)
            h, w = x.shape[-2:]
            x = F.interpolate(x, size=(input_size, input_size), mode="bilinear", align_corners=False)
            pred = model(pixel_values=_normalise(x, model.config.model_type)).predicted_depth  # (n, S, S)
            pred = F.interpolate(pred[:, None], size=(h, w), mode="bilinear", align_corners=False)[:, 0]  # (n, H, W)
            out.append(pred)
    return torch.cat(out)


def _batch(
    rgb: Tensor, depth: Tensor, index: Tensor, step: int, cfg: TrainConfig
) -> tuple[Tensor, Tensor, Tensor]:
    """The augmented batch of ``step``: depends only on ``(cfg.seed, step)``."""
    g = torch.Generator().manual_seed(step_seed(cfg.seed, step))
    pick = index[torch.randint(len(index), (cfg.batch_size,), generator=g)]
    h, w = rgb.shape[1:3]
    xs, ds = [], []
    for i in pick.tolist():
        frac = cfg.min_crop + (1.0 - cfg.min_crop) * float(torch.rand((), generator=g))
        ch, cw = max(2, round(h * frac)), max(2, round(w * frac))
        top = int(torch.randint(h - ch + 1, (), generator=g))
        left = int(torch.randint(w - cw + 1, (), generator=g))
        x = rgb[i, top : top + ch, left : left + cw].permute(2, 0, 1).float().div(255.0)  # (3, ch, cw)
        d = depth[i, top : top + ch, left : left + cw]  # (ch, cw)
        if float(torch.rand((), generator=g)) < 0.5:
            x, d = x.flip(-1), d.flip(-1)
        xs.append(F.interpolate(x[None], size=(cfg.input_size,) * 2, mode="bilinear", align_corners=False)[0])
        ds.append(F.interpolate(d[None, None], size=(cfg.input_size,) * 2, mode="nearest")[0, 0])
    x, gt = torch.stack(xs), torch.stack(ds)  # (B, 3, S, S), (B, S, S)
    valid = (gt > 0) & (gt < cfg.max_depth)
    from .model import PRETRAINABLE

    return _normalise(x, PRETRAINABLE[cfg.kind].model_type), gt, valid


def _lr_lambda(cfg: TrainConfig) -> Callable[[int], float]:
    def f(step: int) -> float:
        if step < cfg.warmup:
            return (step + 1) / cfg.warmup
        t = (step - cfg.warmup) / max(1, cfg.steps - cfg.warmup)
        return 0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, t)))

    return f


def _save_state(path: Path, model: Any, opt: Any, sched: Any, meta: dict[str, Any]) -> None:
    """Write the training state atomically: tensors under ``model/`` and ``optimizer/``, the rest
    as JSON in the ``state`` metadata entry."""
    opt_tensors, opt_meta = flatten_optimizer(opt.state_dict())
    tensors = {f"model/{k}": v.detach().cpu().clone() for k, v in model.state_dict().items()}
    tensors.update({f"optimizer/{k}": v for k, v in opt_tensors.items()})
    header = json.dumps({**meta, "optimizer": opt_meta, "scheduler": sched.state_dict()})
    atomic_write(path, lambda p: save_file(tensors, str(p), metadata={"state": header}))


def _load_state(path: Path) -> tuple[dict[str, Tensor], dict[str, Any], dict[str, Any]]:
    """``(model state dict, optimizer state dict, the rest)`` of a state written by :func:`_save_state`.

    Raises:
        WeightsError: the file is unreadable or not such a state (the path is named).
    """
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = json.loads((f.metadata() or {})["state"])
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        model = {k.removeprefix("model/"): v for k, v in tensors.items() if k.startswith("model/")}
        opt = {k.removeprefix("optimizer/"): v for k, v in tensors.items() if k.startswith("optimizer/")}
        return model, unflatten_optimizer(opt, meta.pop("optimizer")), meta
    except (OSError, SafetensorError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise WeightsError(f"{path}: corrupt training state ({type(exc).__name__}: {exc}); use another --out") from None


def refuse_pickled_state(out_dir: str | Path) -> None:
    """Raise when ``out_dir`` holds an older version's pickled ``train/state.pt``, which is never loaded.

    Raises:
        ConfigError: naming the file.
    """
    legacy = Path(out_dir) / LEGACY_STATE_FILE
    if legacy.exists():
        raise ConfigError(
            f"{legacy}: a pickled training state of an older version, not loaded (unpickling can run code); "
            "delete it to train again from step 0, or use another --out"
        )


def evaluate_depth(
    model: Any, rgb: Tensor, depth: Tensor, index: Tensor, cfg: TrainConfig
) -> dict[str, float]:
    """Mean abs-rel / delta1 (raw and median-scaled) of ``model`` on images ``index`` (no augmentation)."""
    if len(index) == 0:
        return {}
    pred = predict_depth(model, rgb[index], cfg.input_size)  # (n, H, W)
    gt = depth[index]
    valid = (gt > 0) & (gt < cfg.max_depth)
    out = {}
    for tag, med in (("raw", False), ("median", True)):
        err = depth_errors(pred, gt, valid, median_scale=med)
        out[f"abs_rel_{tag}"] = float(err["abs_rel"].nanmean())
        out[f"delta1_{tag}"] = float(err["delta1"].nanmean())
    return out


def train_expert(
    rgb: UInt8[Tensor, "N H W 3"],
    depth: Float[Tensor, "N H W"],
    out_dir: str | Path,
    cfg: TrainConfig,
    *,
    train_index: Tensor | None = None,
    val_index: Tensor | None = None,
    resume: bool = False,
    stop_after: int | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train (or resume training) an expert on ``rgb -> depth`` and save it into ``out_dir``.

    Args:
        rgb: ``(N, H, W, 3)`` uint8 images.
        depth: ``(N, H, W)`` clean depth in metres (0 = invalid).
        out_dir: output directory: the transformers checkpoint and ``train/state.safetensors``.
        cfg: hyper-parameters.
        train_index: images to train on (default: all).
        val_index: images for the validation metrics at the end (default: none).
        resume: continue from ``train/state.safetensors``; without it an existing state is an error.
        stop_after: return after this many new steps, checkpointed, without saving the final model
            (simulates an interruption; tests).
        progress: tqdm bar.

    Returns:
        ``step`` (reached), ``done``, ``history`` (per-step losses), ``val`` metrics, ``model``, ``seconds``.

    Raises:
        ConfigError: a state exists without ``resume``, it was written with another config, or
            ``out_dir`` holds an older version's pickled ``train/state.pt``.
        WeightsError: the state file is corrupt.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    state_path = out / STATE_FILE
    refuse_pickled_state(out)
    train_index = torch.arange(len(rgb)) if train_index is None else train_index
    val_index = torch.zeros(0, dtype=torch.long) if val_index is None else val_index
    torch.manual_seed(cfg.seed)
    model = build_depth_model(cfg.variant, cfg.max_depth, cfg.kind)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, _lr_lambda(cfg))
    step, history, seconds = 0, [], 0.0
    if state_path.exists():
        if not resume:
            raise ConfigError(f"{state_path} exists: pass --resume to continue that run, or use another --out")
        model_state, opt_state, state = _load_state(state_path)
        now = cfg.model_dump()
        diff = {k: (v, now.get(k)) for k, v in state["config"].items() if now.get(k) != v}
        diff.pop("checkpoint_seconds", None)
        if diff:
            shown = ", ".join(f"{k}={a!r} (saved) vs {b!r} (now)" for k, (a, b) in diff.items())
            raise ConfigError(f"{state_path} was trained with another config: {shown}; use another --out")
        model.load_state_dict(model_state)
        opt.load_state_dict(opt_state)
        sched.load_state_dict(state["scheduler"])
        step, history, seconds = state["step"], state["history"], state["seconds"]

    def save_state() -> None:
        _save_state(
            state_path, model, opt, sched,
            {"config": cfg.model_dump(), "step": step, "history": history, "seconds": seconds + time.perf_counter() - t_start},
        )  # fmt: skip

    def on_term(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # SIGTERM (kill, schedulers) saves the state like Ctrl-C

    previous = signal.signal(signal.SIGTERM, on_term) if threading.current_thread() is threading.main_thread() else None
    t_start = last_save = time.perf_counter()
    bar = tqdm(total=cfg.steps, initial=step, desc=f"pretrain {cfg.variant}", unit="step", disable=not progress)
    new = 0
    model.train()
    try:
        while step < cfg.steps:
            x, gt, valid = _batch(rgb, depth, train_index, step, cfg)
            pred = model(pixel_values=x).predicted_depth  # (B, S, S)
            loss, terms = depth_loss(pred, gt, valid, grad_weight=cfg.grad_weight, variance_focus=cfg.variance_focus)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            sched.step()
            step += 1
            new += 1
            history.append({"step": step, "lr": opt.param_groups[0]["lr"], **terms})
            bar.update(1)
            bar.set_postfix(loss=f"{terms['loss']:.3f}")
            if stop_after is not None and new >= stop_after:
                break
            if time.perf_counter() - last_save > cfg.checkpoint_seconds:
                save_state()
                last_save = time.perf_counter()
    except KeyboardInterrupt:
        save_state()
        raise
    finally:
        bar.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    save_state()
    total_s = seconds + time.perf_counter() - t_start
    done = step >= cfg.steps
    val: dict[str, float] = {}
    if done:
        model.eval()
        val = evaluate_depth(model, rgb, depth, val_index, cfg)
        _save_model(model, out)
    return {"step": step, "done": done, "history": history, "val": val, "model": model.eval(), "seconds": total_s}


def _save_model(model: torch.nn.Module, out: Path) -> None:
    """``save_pretrained`` into a temporary directory beside ``out``, then each file moved into
    ``out`` (weights first, ``config.json``, which marks the directory a model, last): a process
    killed here leaves the previous files or the new ones, never half of one."""
    with tempfile.TemporaryDirectory(prefix=".save.", dir=out) as tmp:
        model.save_pretrained(tmp)
        names = sorted(os.listdir(tmp), key=lambda n: n == "config.json")
        for name in names:
            os.replace(Path(tmp) / name, out / name)


def write_card(out_dir: str | Path, card: dict[str, Any]) -> None:
    """``expert_card.json`` and a README.md of the expert (data, training, metrics)."""
    out = Path(out_dir)
    atomic_write_text(out / "expert_card.json", json.dumps(card, indent=1, default=str) + "\n")
    data, train, metrics = card.get("data", {}), card.get("training", {}), card.get("metrics", {})
    kind = card.get("kind", "depth_anything_v2")
    lines = [
        f"# Depth expert `{kind}` / variant `{train.get('variant')}`",
        "",
        f"A model of architecture {card.get('architecture', kind)} "
        "pretrained by `spatialactor pretrain-expert` from RGB to clean simulated depth. Use it as",
        "",
        f"    depth_expert: {{kind: {kind}, variant: {train.get('variant')}, "
        f"weights: {{name: pretrained-expert, path: {out}}}}}",
        "",
        "## Data",
        "",
        f"- suite `{data.get('suite')}`, tasks: {', '.join(data.get('tasks', []))}",
        f"- {data.get('renders')} renders ({data.get('scenes_per_task')} scenes per task x {data.get('arm_poses')} "
        f"arm poses x {len(data.get('views', []))} views) at {data.get('size')}x{data.get('size')}",
        f"- cameras: {', '.join(data.get('views', []))}; pose jitter {data.get('pose_jitter')} m; "
        f"light jitter {data.get('light_jitter')}; arm noise {data.get('arm_noise')} rad",
        f"- seeds: {data.get('seeds_rule')}",
        "",
        "## Training",
        "",
        "```json",
        json.dumps(train, indent=1),
        "```",
        "",
        "## Metrics (validation renders: held-out training-seed scenes)",
        "",
        "```json",
        json.dumps(metrics, indent=1),
        "```",
        "",
    ]
    atomic_write_text(out / "README.md", "\n".join(lines))
