"""The 3D rotary encoding follows the paper's equations; its q/k variant is translation invariant."""

from __future__ import annotations

import math

import torch
from torch.testing import assert_close

from spatialactor_builtins.posenc import Rotary3D, rotary3d_tables
from spatialactor_core.transformer import SpatialTransformer, apply_rotary, rotate_pairs


def test_rot_swaps_pairs() -> None:
    assert rotate_pairs(torch.tensor([1.0, 2.0, 3.0, 4.0])).tolist() == [-2.0, 1.0, -4.0, 3.0]


def test_features_mode_matches_hand_computed_equations() -> None:
    # D = 12: d = 4 dims per axis, k = 0, 1, omega = (1, 10000^(-2/4) = 0.01).
    enc = Rotary3D(width=12, base=10000.0, on_features=True, scale=1.0)
    h = torch.arange(1.0, 13.0)
    x, y, z = 0.3, -0.7, 1.2
    out = enc(h.view(1, 1, 12), torch.tensor([[[x, y, z]]]), (1, 1)).view(12)
    expected = []
    for axis, u in enumerate((x, y, z)):
        for k, omega in enumerate((1.0, 0.01)):
            i = 4 * axis + 2 * k
            c, s = math.cos(omega * u), math.sin(omega * u)
            expected += [h[i] * c - h[i + 1] * s, h[i + 1] * c + h[i] * s]
    assert_close(out, torch.tensor(expected), atol=1e-6, rtol=0)
    assert enc.qk_rotary(torch.zeros(1, 1, 3), 6) is None


def test_tables_layout_and_scale() -> None:
    cos, sin = rotary3d_tables(torch.tensor([2.0, 0.0, 0.0]), 6, 10000.0)  # d = 2: one frequency, omega = 1
    assert_close(cos, torch.tensor([math.cos(2.0)] * 2 + [1.0] * 4))
    assert_close(sin, torch.tensor([math.sin(2.0)] * 2 + [0.0] * 4))
    enc = Rotary3D(width=6, base=10000.0, on_features=True, scale=3.0)
    tokens = torch.randn(1, 1, 6)
    xyz = torch.tensor([[[0.1, 0.2, 0.3]]])
    assert_close(enc(tokens, xyz, (1, 1)), apply_rotary(tokens, *rotary3d_tables(3.0 * xyz, 6, 10000.0)))


def test_width_not_divisible_by_six_leaves_the_remainder_unrotated() -> None:
    # D = 512 (the paper): d = 170 dims per axis (85 frequencies), 510 rotated, the last 2 unrotated.
    xyz = torch.tensor([0.3, -0.2, 0.5])
    cos, sin = rotary3d_tables(xyz, 512, 10000.0)
    assert_close(cos[-2:], torch.ones(2)) and assert_close(sin[-2:], torch.zeros(2))
    omega_1 = 10000.0 ** (-2 / 170)
    assert_close(cos[172:174], torch.full((2,), math.cos(omega_1 * -0.2)))  # y axis starts at 170
    assert_close(cos[:170], rotary3d_tables(xyz, 510, 10000.0)[0][:170])
    enc = Rotary3D(width=512, base=10000.0, on_features=True, scale=1.0)
    tokens = torch.randn(1, 1, 512)
    assert_close(enc(tokens, xyz.view(1, 1, 3), (1, 1))[..., -2:], tokens[..., -2:])


def test_qk_mode_attention_logit_is_translation_invariant() -> None:
    enc = Rotary3D(width=48, base=10000.0, on_features=False, scale=1.0)
    tokens = torch.randn(1, 2, 48)
    xyz = torch.tensor([[[0.1, -0.2, 0.3], [0.4, 0.25, -0.1]]])
    assert_close(enc(tokens, xyz, (1, 2)), tokens)  # identity on features
    q, k = torch.randn(2, 24), torch.randn(2, 24)

    def logit(points: torch.Tensor) -> torch.Tensor:
        t = enc.qk_rotary(points, 24)
        assert t is not None and t.cos.shape == (1, 2, 24)
        return apply_rotary(q[0], t.cos[0, 0], t.sin[0, 0]) @ apply_rotary(k[1], t.cos[0, 1], t.sin[0, 1])

    shifted = xyz + torch.tensor([0.5, -1.3, 0.8])
    assert_close(logit(shifted), logit(xyz), atol=1e-5, rtol=1e-5)
    assert not torch.allclose(logit(xyz * 2), logit(xyz), atol=1e-3)  # but it does see relative position


def test_qk_rotary_makes_view_attention_translation_invariant() -> None:
    torch.manual_seed(0)
    enc = Rotary3D(width=24, base=100.0, on_features=False, scale=1.0)
    net = SpatialTransformer(24, heads=2, view_layers=2, scene_layers=0, ffn_mult=2, dropout=0.0).eval()
    tokens, xyz = torch.randn(1, 2, 5, 24), torch.randn(2, 5, 3)
    text, mask = torch.randn(1, 3, 24), torch.ones(1, 3, dtype=torch.bool)
    out = net(tokens, text, mask, enc.qk_rotary(xyz, net.head_dim))
    moved = net(tokens, text, mask, enc.qk_rotary(xyz + torch.tensor([1.0, 2.0, -3.0]), net.head_dim))
    assert_close(moved, out, atol=1e-5, rtol=1e-5)
    assert not torch.allclose(net(tokens, text, mask, enc.qk_rotary(2 * xyz, net.head_dim)), out, atol=1e-4)
