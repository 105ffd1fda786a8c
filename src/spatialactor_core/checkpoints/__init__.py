"""Checkpoints: the one home of their format, of saving and loading them, and of finding them.

A **policy checkpoint** (:mod:`.policy`) is a directory with ``model.safetensors`` (the state
dict) and ``config.json`` (the resolved pipeline config, its hash, the sha256 of the weights file
and the distribution that provided each slot's kind), the way ``save_pretrained`` /
``from_pretrained`` own theirs: :func:`load_config` returns the validated config, and
:func:`load_policy` the policy built from it with its weights. A **training checkpoint**
(:mod:`.training`) is a policy checkpoint plus the optimizer and the run's state, under
``<run>/checkpoints/step-NNNNNNN``; :func:`find_checkpoint` and :func:`latest_checkpoint`
(:mod:`.find`) turn a run directory into its newest complete checkpoint. Every file is written
atomically and checked against its recorded sha256 on load (:mod:`.integrity`).
"""

from .find import find_checkpoint, latest_checkpoint
from .integrity import file_sha256, verify_sha256
from .policy import (
    CONFIG_FILE,
    WEIGHTS_FILE,
    kind_providers,
    load_config,
    load_policy,
    load_policy_weights,
    read_checkpoint_config,
    read_model_config,
    save_policy,
)
from .training import (
    OPTIMIZER_FILE,
    STATE_FILE,
    flatten_optimizer,
    load_training_state,
    save_training_state,
    unflatten_optimizer,
)

__all__ = [
    "CONFIG_FILE",
    "OPTIMIZER_FILE",
    "STATE_FILE",
    "WEIGHTS_FILE",
    "file_sha256",
    "find_checkpoint",
    "flatten_optimizer",
    "kind_providers",
    "latest_checkpoint",
    "load_config",
    "load_policy",
    "load_policy_weights",
    "load_training_state",
    "read_checkpoint_config",
    "read_model_config",
    "save_policy",
    "save_training_state",
    "unflatten_optimizer",
    "verify_sha256",
]
