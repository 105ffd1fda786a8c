"""The seed layout: training demos, evaluation episodes and held-out demos never share a seed."""

from __future__ import annotations

import pytest

from spatialactor_core.seeds import (
    DEMO_BLOCK_STRIDE,
    DEMO_BLOCKS,
    DEMO_SLOT_STRIDE,
    EVAL_SEED_BASE,
    HELDOUT_SEED0,
    demo_seed,
    demo_seeds,
    episode_seed,
    expert_scene_seed,
    step_seed,
)


def test_the_uses_draw_from_disjoint_ranges():
    training = {s for v in range(4) for i in range(100) for s in demo_seeds(0, v, i, 20)}
    assert len(training) == 4 * 100 * 20  # no two (variation, slot, attempt) share a seed
    assert demo_seed(0, 99, 99, DEMO_SLOT_STRIDE - 1) < EVAL_SEED_BASE  # 100 variations of training demos
    assert episode_seed(0, 0) == EVAL_SEED_BASE and episode_seed(99, 99_999) < HELDOUT_SEED0
    assert demo_seed(HELDOUT_SEED0, 0, 0) == HELDOUT_SEED0
    assert expert_scene_seed(5, 3) == (demo_seed(0, 2, 1), 2)


def test_more_than_100_demos_per_variation_draw_from_blocks_above_every_other_range():
    """Slots 100 and up (320 demos of a one-variation task) keep the first 100 slots' seeds and
    stay disjoint from each other, from the evaluation episodes and from the held-out sets."""
    assert demo_seed(0, 0, 99, 5) == 99_005 and demo_seed(0, 0, 100) == DEMO_BLOCK_STRIDE
    training = {s for i in range(320) for s in demo_seeds(0, 0, i, 20)}
    heldout = {s for i in range(320) for s in demo_seeds(HELDOUT_SEED0, 0, i, 20)}
    evaluation = {episode_seed(s, e) for s in range(3) for e in range(1000)}
    assert len(training) == len(heldout) == 320 * 20 and not (training & heldout) and not (training & evaluation)
    assert demo_seed(HELDOUT_SEED0, 99, DEMO_BLOCKS * 100 - 1, DEMO_SLOT_STRIDE - 1) < 2**31


def test_a_slot_or_attempt_past_its_stride_is_refused():
    with pytest.raises(ValueError, match="attempt=1000"):
        demo_seed(0, 0, 0, DEMO_SLOT_STRIDE)
    with pytest.raises(ValueError, match="slot=2000 is outside the 2000 demo slots"):
        demo_seed(0, 0, 2000)
    with pytest.raises(ValueError, match="variation=100"):
        demo_seed(0, 100, 0)
    with pytest.raises(ValueError, match="max_attempts=1001"):
        demo_seeds(0, 0, 0, DEMO_SLOT_STRIDE + 1)
    with pytest.raises(ValueError, match="leaves the training seed range"):
        expert_scene_seed(10**9, 1)
    assert step_seed(0, 5) == 5 and step_seed(1, 0) != step_seed(0, 1)
