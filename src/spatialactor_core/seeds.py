"""The seed layout: every seed the project draws, from one place, disjoint by construction.

* **Demonstrations** (``spatialactor demos``): demo ``slot`` of ``variation`` tries the seeds
  ``seed0 + 100_000 * variation + 1_000 * slot + attempt`` (:func:`demo_seeds`) for its first 100
  slots; slot ``100 * b + i`` (a set of more than 100 demos per variation, the data-scaling table's
  320 of a one-variation task) adds ``100_000_000 * b`` to slot ``i``'s seeds, above every other
  range. Training sets use ``seed0 = 0``; held-out sets (keyframe errors) use :data:`HELDOUT_SEED0`.
* **Evaluation episodes**: episode ``e`` of evaluation seed ``s`` resets with
  ``10_000_000 + 100_000 * s + e`` (:func:`episode_seed`), above every training demo's seed of
  the first 100 slots (and below the blocks of the later ones).
* **Held-out demonstrations** start at ``20_000_000``, above the evaluation episodes too.
* **Depth-expert pre-training scenes** are training-demo seeds (:func:`expert_scene_seed`), so they
  never show an evaluation scene.
* **Camera jitter** (the Colosseum ``camera_pose`` perturbation) draws from its own stream of the
  episode's seed (:func:`camera_jitter_seed`), so that jittering does not move the scene's objects.
* **Training steps**: every random draw of step ``k`` of a run with ``train.seed`` comes from
  :func:`step_seed` (resuming a run repeats the uninterrupted run's draws).
"""

from __future__ import annotations

__all__ = [
    "DEMO_BLOCKS",
    "DEMO_BLOCK_STRIDE",
    "DEMO_SLOT_STRIDE",
    "DEMO_VARIATION_STRIDE",
    "EVAL_SEED_BASE",
    "HELDOUT_SEED0",
    "OFFLINE_SEED",
    "camera_jitter_seed",
    "demo_seed",
    "demo_seeds",
    "episode_seed",
    "expert_scene_seed",
    "step_seed",
]

DEMO_VARIATION_STRIDE = 100_000
DEMO_SLOT_STRIDE = 1_000
DEMO_BLOCK_STRIDE = 100_000_000  # slots 100 * b .. 100 * b + 99 of every variation, b >= 1
DEMO_BLOCKS = 20  # up to 2000 demos per variation, every seed below 2**31
EVAL_SEED_BASE = 10_000_000
EVAL_SEED_STRIDE = 100_000  # per evaluation seed: room for 100_000 episodes
HELDOUT_SEED0 = 20_000_000
STEP_SEED_STRIDE = 1_000_003
CAMERA_JITTER_OFFSET = 104_729
OFFLINE_SEED = 0
"""The noise draws of the offline (held-out keyframe) evaluation: the same for every table row."""


def demo_seed(seed0: int, variation: int, slot: int, attempt: int = 0) -> int:
    """The seed of ``attempt`` at demo ``slot`` of ``variation`` in a set that starts at ``seed0``.

    Raises:
        ValueError: ``attempt`` would reach the next slot's seeds, ``variation`` the evaluation
            episodes', or ``slot`` is past the last block.
    """
    slots = DEMO_VARIATION_STRIDE // DEMO_SLOT_STRIDE
    if not 0 <= attempt < DEMO_SLOT_STRIDE:
        raise ValueError(f"attempt={attempt} is outside the seed stride {DEMO_SLOT_STRIDE} of a demo slot")
    if not 0 <= variation < EVAL_SEED_BASE // DEMO_VARIATION_STRIDE:
        raise ValueError(f"variation={variation} is outside the {EVAL_SEED_BASE // DEMO_VARIATION_STRIDE} variations of a set")
    if not 0 <= slot < slots * DEMO_BLOCKS:
        raise ValueError(f"slot={slot} is outside the {slots * DEMO_BLOCKS} demo slots of a variation")
    block, slot = divmod(slot, slots)
    return seed0 + DEMO_BLOCK_STRIDE * block + DEMO_VARIATION_STRIDE * variation + DEMO_SLOT_STRIDE * slot + attempt


def demo_seeds(seed0: int, variation: int, slot: int, max_attempts: int) -> list[int]:
    """The seeds tried, in order, for demo ``slot`` of ``variation``."""
    if max_attempts > DEMO_SLOT_STRIDE:
        raise ValueError(f"max_attempts={max_attempts} exceeds the seed stride {DEMO_SLOT_STRIDE}")
    return [demo_seed(seed0, variation, slot, j) for j in range(max_attempts)]


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of evaluation ``episode`` under evaluation seed ``seed``."""
    return EVAL_SEED_BASE + EVAL_SEED_STRIDE * seed + episode


def expert_scene_seed(scene: int, num_variations: int) -> tuple[int, int]:
    """``(seed, variation)`` of depth-pretraining scene ``scene``: variation ``scene mod V``, slot
    ``i = scene // V``, the training-demo seed of slot ``i mod 100``, attempt ``i // 100``.

    Raises:
        ValueError: the scene's seed would leave the training seeds (below :data:`EVAL_SEED_BASE`).
    """
    slots = DEMO_VARIATION_STRIDE // DEMO_SLOT_STRIDE
    variation, i = scene % num_variations, scene // num_variations
    try:
        seed = demo_seed(0, variation, i % slots, i // slots)
    except ValueError:
        seed = -1
    if not 0 <= seed < EVAL_SEED_BASE:
        raise ValueError(f"scene {scene}: its seed leaves the training seed range [0, {EVAL_SEED_BASE})")
    return seed, variation


def camera_jitter_seed(episode: int) -> int:
    """The seed of the camera-pose jitter of the episode reset with seed ``episode``."""
    return episode + CAMERA_JITTER_OFFSET


def step_seed(seed: int, step: int) -> int:
    """The seed of every random draw of training ``step`` in a run seeded ``seed``."""
    return (seed * STEP_SEED_STRIDE + step) % (2**63 - 1)
