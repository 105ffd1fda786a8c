"""The training loop: LAMB, warm-up + cosine decay, SE(3) augmentation, noise, checkpoints, DDP.

Every random draw of step ``k`` (batch indices, noise, augmentation, dropout) comes from a
generator seeded by ``(seed, k)``, so a run resumed from a checkpoint continues exactly as the
uninterrupted run would have.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ..catalog import Catalog, Resolved
from ..checkpoints import find_checkpoint, latest_checkpoint, load_policy_weights, load_training_state, save_training_state
from ..config.base import config_hash
from ..config.registry_file import flatten
from ..devices import resolve_device
from ..errors import ConfigError, SpatialActorError
from ..outdirs import check_output_dir
from ..seeds import step_seed
from ..sensors import PROPRIO_DIM, PROPRIO_LAYOUT
from ..workspace import check_targets_inside
from .augment import SE3Augmentation
from .stop import StopRequest
from .targets import make_target

__all__ = ["TrainResult", "TrainingError", "TrainingStopped", "run_dir_for", "train"]


class TrainingError(SpatialActorError):
    """Training cannot continue (a non-finite loss, a config mismatch on resume)."""


class TrainingStopped(TrainingError):
    """Training was asked to stop (SIGTERM) and did, after checkpointing the step it had finished."""


@dataclass
class TrainResult:
    """Where a run lives and how it ended."""

    run_dir: Path
    checkpoint: Path
    steps: int
    losses: list[dict[str, float | int]] = field(default_factory=list)  # per step: its number and loss terms
    mlflow_run_id: str | None = None
    reused: bool = False


def run_dir_for(runs_dir: Path, resolved: Resolved, data_fingerprint: str) -> Path:
    """``<runs_dir>/<entry>-<config hash>-d<data fingerprint>``: one directory per distinct resolved
    config and dataset (:attr:`~spatialactor_core.data.dataset.KeyframeDataset.fingerprint`)."""
    return Path(runs_dir) / f"{resolved.name}-{resolved.hash}-d{data_fingerprint[:8]}"


class _LossModule(nn.Module):
    """Wraps the policy so that DDP sees the loss computation as its forward."""

    def __init__(self, policy: nn.Module) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, obs: Any, target: Any) -> dict[str, torch.Tensor]:
        return self.policy.loss(obs, target)


def _distributed() -> tuple[int, int]:
    """``(rank, world size)``; initialises the process group under ``torchrun``."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world == 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), world


def train(
    catalog: Catalog,
    resolved: Resolved,
    *,
    data_dir: Path,
    runs_dir: Path,
    resume: bool = False,
    tracking_uri: str | None = None,
    device: str | None = None,
    progress: bool = True,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
    milestones: tuple[int, ...] = (),
    _init_chain: tuple[str, ...] = (),
) -> TrainResult:
    """Train the resolved experiment on the demonstrations in ``data_dir``.

    ``milestones``: steps that are also checkpointed and whose checkpoints are never pruned
    (``<run_dir>/checkpoints/step-NNNNNNN``), for learning curves.

    A run directory that already holds a finished run of the same config and data is re-used as it
    is; one that holds an unfinished run needs ``resume=True`` (nothing is ever overwritten).

    Raises:
        ConfigError: an existing run without ``resume``, or a config hash or dataset fingerprint
            that differs from the run's; an unknown ``device`` or a GPU this machine lacks; a
            ``runs_dir`` that is a file or read-only; a tracking URI mlflow cannot use.
        TrainingError: a non-finite loss (the step and the loss terms are named).
        TrainingStopped: SIGTERM arrived; the step in progress was finished and checkpointed, and
            the same call with ``resume=True`` continues from it.
        DatasetError: a missing or empty dataset, or a damaged episode file (named, before any step).
    """
    from ..data.dataset import KeyframeDataset, collate
    from ..data.noise import apply_depth_noise

    cfg = resolved.config
    tcfg = cfg.train
    rank, world = _distributed()
    if tcfg.batch_size % world:
        raise ConfigError(f"train.batch_size={tcfg.batch_size} is not divisible by the {world} processes")
    dev = resolve_device(device)  # ConfigError for an unknown device or a GPU this machine lacks
    if world > 1 and dev.type == "cuda":
        dev = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    dataset = KeyframeDataset.for_data(data_dir, cfg.data, views=cfg.pipeline.model.views)
    fingerprint = dataset.fingerprint
    run_dir = run_dir_for(runs_dir, resolved, fingerprint)
    ckpt = latest_checkpoint(run_dir)
    start_step, state = 0, {}
    if ckpt is not None:
        _, state = load_training_state(ckpt)
        if state.get("config_hash") != resolved.hash:
            raise ConfigError(
                f"{run_dir}: checkpoint has config hash {state.get('config_hash')}, this config is {resolved.hash}"
            )
        if state.get("data_fingerprint", fingerprint) != fingerprint:
            raise ConfigError(
                f"{run_dir}: trained on the dataset {state.get('data_dir')} (fingerprint {state['data_fingerprint']}), "
                f"not on {data_dir} (fingerprint {fingerprint}); pass the run's --data, or use another --runs"
            )
        if state["step"] >= tcfg.steps:
            return TrainResult(run_dir, ckpt, state["step"], state.get("losses", []), state.get("mlflow_run_id"), True)
        if not resume:
            raise ConfigError(f"{run_dir}: an unfinished run exists at step {state['step']}; pass --resume to continue it")
        start_step = state["step"]
    check_output_dir(runs_dir, "runs directory")  # before any work that writes

    init = None
    if ckpt is None and tcfg.init_from is not None:
        init = _init_checkpoint(
            catalog, resolved, data_dir=data_dir, runs_dir=runs_dir, tracking_uri=tracking_uri, device=device,
            progress=progress, chain=(*_init_chain, resolved.name),
        )  # fmt: skip
    check_targets_inside(
        dataset.target_positions(), cfg.pipeline.model.workspace_bounds, recorded=dataset.recorded_workspaces()
    )
    torch.manual_seed(tcfg.seed)
    policy = catalog.build(cfg).to(dev)
    if init is not None:  # fine-tuning: the weights of another run, then a fresh optimizer and schedule
        load_policy_weights(policy, init)
    params = [p for p in policy.parameters() if p.requires_grad]
    from timm.optim import Lamb
    from timm.scheduler import CosineLRScheduler

    lr = tcfg.lr * tcfg.batch_size / tcfg.lr_reference_batch
    optimizer = Lamb(params, lr=lr, weight_decay=tcfg.weight_decay)
    schedule = CosineLRScheduler(
        optimizer, t_initial=tcfg.steps, warmup_t=tcfg.warmup_steps, warmup_lr_init=lr * 1e-2,
        lr_min=lr * 1e-2, t_in_epochs=False,
    )  # fmt: skip
    if ckpt is not None:
        opt_state, _ = load_training_state(ckpt)
        load_policy_weights(policy, ckpt)
        optimizer.load_state_dict(opt_state)
    module: nn.Module = _LossModule(policy)
    if world > 1:
        module = nn.parallel.DistributedDataParallel(
            module, device_ids=[dev.index] if dev.type == "cuda" else None, find_unused_parameters=True
        )

    from ..tracking import Tracker, default_tracking_uri

    tracker = Tracker(
        experiment="spatialactor",
        run_name=run_dir.name,
        tracking_uri=tracking_uri or default_tracking_uri(runs_dir),
        tags={"config_name": resolved.name, "ablations": ",".join(resolved.toggles), "config_hash": resolved.hash,
              "preset": resolved.preset},
        run_id=state.get("mlflow_run_id"),
        enabled=rank == 0,
    )  # fmt: skip
    if rank == 0:
        tracker.log_params(flatten(cfg.model_dump(mode="json")))
        if ckpt is None:
            tracker.log_dict(cfg.model_dump(mode="json"), "config.json")
            tracker.log_dict(_plugin_versions(catalog), "plugins.json")
    # steps re-run after a kill (from the last checkpoint up to the kill) were logged already
    logged = tracker.last_logged_step("train/total") if ckpt is not None else 0

    if tcfg.aug_moves_tcp and cfg.pipeline.model.proprio_dim != PROPRIO_DIM:
        raise ConfigError(
            f"train.aug_moves_tcp needs the suite's proprio layout ({PROPRIO_DIM} values, TCP pose at 9:16); "
            f"model.proprio_dim is {cfg.pipeline.model.proprio_dim}"
        )
    tcp = (PROPRIO_LAYOUT["tcp_xyz"], PROPRIO_LAYOUT["tcp_quat"]) if tcfg.aug_moves_tcp else None
    augment = SE3Augmentation(tcfg.aug_translation, tcfg.aug_yaw_deg, cfg.pipeline.model.workspace_bounds, tcp=tcp)
    noise = None if tcfg.noise == "none" else tcfg.noise
    rot_bins = policy.head.rot_bins
    use_amp = tcfg.amp and dev.type == "cuda"
    losses: list[dict[str, float | int]] = list(state.get("losses", []))
    aug_counts = dict(state.get("augmentation", {"samples": 0, "fallbacks": 0}))
    local_batch = tcfg.batch_size // world
    bar = _progress(progress and rank == 0, start_step, tcfg.steps)
    last_ckpt_time = time.monotonic()
    module.train()
    stop = StopRequest().install()  # SIGTERM: finish the step, checkpoint it, stop
    try:
        for step in range(start_step, tcfg.steps):
            step_start = time.perf_counter()
            gen = torch.Generator().manual_seed(step_seed(tcfg.seed, step))
            index = torch.randint(len(dataset), (tcfg.batch_size,), generator=gen)[rank * local_batch : (rank + 1) * local_batch]
            obs, tgt = collate([dataset[int(i)] for i in index])
            if noise is not None:
                obs = apply_depth_noise(obs, noise, gen)
            obs, xyz, quat, fell_back = augment(obs, tgt["xyz"], tgt["quat"], gen)
            aug_counts["samples"] += len(fell_back)
            aug_counts["fallbacks"] += int(fell_back.sum())
            target = make_target(xyz, quat, tgt, rot_bins)
            obs, target = obs.to(dev), _target_to(target, dev)
            torch.manual_seed(step_seed(tcfg.seed, step))
            schedule.step_update(step)
            with torch.autocast(dev.type, enabled=use_amp, dtype=torch.bfloat16):
                terms = module(obs, target)
            total = terms["total"]
            if not torch.isfinite(total):
                raise TrainingError(
                    f"non-finite loss at step {step}: "
                    + ", ".join(f"{k}={v.item():.4g}" for k, v in terms.items())
                    + f"; last checkpoint: {latest_checkpoint(run_dir)}"
                )
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(params, tcfg.grad_clip)
            optimizer.step()
            record = {k: float(v.detach()) for k, v in terms.items()}
            record["grad_norm"] = float(grad_norm)
            record["lr"] = optimizer.param_groups[0]["lr"]
            record["aug_fallback_fraction"] = aug_counts["fallbacks"] / max(aug_counts["samples"], 1)
            record["step_seconds"] = time.perf_counter() - step_start  # data, noise, augmentation and update
            losses.append({"step": step + 1, **record})
            if rank == 0:
                if step + 1 > logged:
                    tracker.log_metrics({f"train/{k}": v for k, v in record.items()}, step + 1)
                bar.set_postfix(loss=f"{record['total']:.3f}")
                bar.update(1)
            if on_step is not None:
                on_step(step + 1, record)
            done = step + 1 == tcfg.steps
            due = (step + 1) % tcfg.checkpoint_every == 0 or step + 1 in milestones
            stopping = stop.agreed(world, dev) and not done
            if rank == 0 and (done or due or stopping or time.monotonic() - last_ckpt_time > 300):
                ckpt = save_training_state(
                    run_dir, step + 1, policy, optimizer,
                    {"config_hash": resolved.hash, "config_name": resolved.name, "losses": losses,
                     "mlflow_run_id": tracker.run_id, "experiment": cfg.model_dump(mode="json"),
                     "pipeline_hash": config_hash(cfg.pipeline), "world_size": world, "augmentation": aug_counts,
                     "data_fingerprint": fingerprint, "data_dir": str(data_dir)},
                    retain=frozenset(milestones),
                )  # fmt: skip
                last_ckpt_time = time.monotonic()
            if stopping:  # agreed() has set stop.requested
                raise TrainingStopped(
                    f"{run_dir}: stopped by {stop.requested.name} after step {step + 1} of {tcfg.steps}, checkpointed there; "
                    "run the same command with --resume to continue"
                )
    except BaseException as exc:
        if rank == 0:
            tracker.finish("KILLED" if isinstance(exc, (KeyboardInterrupt, TrainingStopped)) else "FAILED")
        raise
    finally:
        stop.restore()
        bar.close()
    if world > 1:
        import torch.distributed as dist

        dist.barrier()
    final = latest_checkpoint(run_dir)
    if rank == 0:
        _report_augmentation(augment, aug_counts, tracker)
        tracker.finish()
    return TrainResult(run_dir, final, tcfg.steps, losses, tracker.run_id)


AUG_FALLBACK_WARN = 0.05
"""Fraction of samples left unaugmented above which a run says so."""


def _report_augmentation(augment: SE3Augmentation, counts: dict[str, int], tracker: Any) -> None:
    """Log how many samples the SE(3) augmentation left unmoved, and warn when it is more than a few."""
    if not augment.enabled or not counts["samples"]:
        return
    fraction = counts["fallbacks"] / counts["samples"]
    tags = {"augmentation_fallback_fraction": f"{fraction:.4f}"}
    if fraction > AUG_FALLBACK_WARN:
        message = (
            f"SE(3) augmentation fell back to the identity for {counts['fallbacks']} of {counts['samples']} samples "
            f"({100 * fraction:.1f} %): its motions take the targets outside model.workspace_bounds"
        )
        warnings.warn(message, stacklevel=2)
        tags["augmentation_warning"] = message
    tracker.set_tags(tags)


def _init_checkpoint(
    catalog: Catalog, resolved: Resolved, *, data_dir: Path, runs_dir: Path, chain: tuple[str, ...], **kwargs: Any
) -> Path:
    """The checkpoint ``train.init_from`` names; for ``entry:NAME``, NAME's run at the same preset
    and sets (``resolved.init_sets``), trained first if it is missing or unfinished."""
    ref = resolved.config.train.init_from
    assert ref is not None
    if not ref.startswith("entry:"):
        return find_checkpoint(ref)  # WeightsError naming the path when it is neither
    name = ref.removeprefix("entry:")
    if name in chain:
        raise ConfigError(f"{resolved.name}: train.init_from cycle: {' -> '.join((*chain, name))}")
    upstream = catalog.resolve_init(resolved)
    assert upstream is not None
    return train(catalog, upstream, data_dir=data_dir, runs_dir=runs_dir, resume=True, _init_chain=chain, **kwargs).checkpoint


def _target_to(target: Any, dev: torch.device) -> Any:
    from dataclasses import fields, replace

    return replace(target, **{f.name: getattr(target, f.name).to(dev) for f in fields(target)})


def _plugin_versions(catalog: Catalog) -> list[dict[str, str]]:
    return [{"name": i.name, "distribution": i.distribution, "version": i.version} for i in catalog.report.loaded]


def _progress(enabled: bool, start: int, total: int) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, initial=start, disable=not enabled, desc="train", unit="step", dynamic_ncols=True)
