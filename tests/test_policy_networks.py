"""Networks: registry, shapes, parameter counts, the TIRL/PE ablation's patch-order invariance, exact shortcuts."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from tirl_phys.errors import InputError
from tirl_phys.policy import NETWORKS, TirlConfig, build_network, network_names
from tirl_phys.policy.networks import EncoderBlock, attention, make_config, patchify

torch.set_num_threads(1)


def _inputs(B: int, seed: int = 0, channels: int = 6):
    g = torch.Generator().manual_seed(seed)
    field = (torch.rand(B, channels, 9, 9, generator=g) < 0.3).float()
    prev = torch.eye(5)[torch.randint(0, 5, (B,), generator=g)]
    pos = torch.randint(0, 80, (B, 2), generator=g).float()
    return field, prev, pos


def test_registry_names_and_configs():
    assert network_names() == ("tirl", "tirl_p", "tirl_m", "tirl_wide", "tirl_deep", "tirl_pe", "res2", "dhc_cnn")
    for name, entry in NETWORKS.items():
        net = build_network(name)
        assert net.name == name and isinstance(net, entry.cls)
        assert isinstance(net.config, entry.config_cls)
    with pytest.raises(InputError, match="unknown network 'vit'.*tirl"):
        build_network("vit")


@pytest.mark.parametrize("name", network_names())
def test_shapes_and_gradients(name):
    net = build_network(name, seed=0)
    field, prev, pos = _inputs(7, channels=net.in_channels)
    q = net(field, prev, pos)
    assert q.shape == (7, 5) and q.dtype == torch.float32 and torch.isfinite(q).all()
    q.sum().backward()
    assert all(p.grad is not None for p in net.parameters()), "every parameter takes part in the output"


@pytest.mark.parametrize("name", network_names())
def test_seeded_build_is_deterministic_and_isolated(name):
    torch.manual_seed(123)
    before = torch.rand(1)
    a, b = build_network(name, seed=5), build_network(name, seed=5)
    c = build_network(name, seed=6)
    torch.manual_seed(123)
    assert torch.equal(torch.rand(1), before), "a seeded build leaves the global RNG alone"
    x = _inputs(4, channels=a.in_channels)
    assert torch.equal(a(*x), b(*x))
    assert not torch.equal(a(*x), c(*x))


def test_tirl_parameter_count_matches_the_architecture():
    c = TirlConfig()
    D, F, Hh = c.dim, c.ffn, c.head_hidden
    block = 2 * 2 * D + (D * 3 * D + 3 * D) + (D * D + D) + (D * F + F) + (F * D + D)  # 2 LNs, qkv, proj, MLP
    expected = (54 * D + D) + D + (7 * D + D) + 10 * D + c.depth * block + 2 * D + (D * Hh + Hh) + (Hh * 5 + 5)
    assert build_network("tirl").num_parameters() == expected == 109_317  # the probe's 109k model
    assert build_network("tirl_pe").num_parameters() == expected - 10 * D


def test_patchify_layout():
    field = torch.arange(6 * 81, dtype=torch.float32).reshape(1, 6, 9, 9)
    p = patchify(field)  # [1, 9, 54]
    # patch 5 = patch row 1, patch col 2: rows 3..5, cols 6..8; flattened (channel, dy, dx)
    want = torch.stack([field[0, c, 3 + dy, 6 + dx] for c in range(6) for dy in range(3) for dx in range(3)])
    assert torch.equal(p[0, 5], want)


def test_last_block_shortcut_is_exact():
    net = build_network("tirl", seed=1, depth=3)
    x = _inputs(16)
    full = net.head(net.encode(*x)[:, 0])  # all tokens through all blocks
    assert torch.allclose(net(*x), full, atol=1e-6)
    blk = EncoderBlock(32, 4, 64)
    t = torch.randn(5, 10, 32)
    assert torch.allclose(blk(t, first_only=True)[:, 0], blk(t)[:, 0], atol=1e-6)


def test_attention_matches_the_fused_kernel():
    q, k, v = torch.randn(3, 4, 10, 16), torch.randn(3, 4, 10, 16), torch.randn(3, 4, 10, 16)
    assert torch.allclose(attention(q, k, v), torch.nn.functional.scaled_dot_product_attention(q, k, v), atol=1e-6)
    q = torch.randn(3, 4, 10, 16) * 30  # large logits: the max shift keeps exp finite
    assert torch.allclose(attention(q, k, v), torch.nn.functional.scaled_dot_product_attention(q, k, v), atol=1e-5)


def _permute_patches(field: torch.Tensor, perm: list[int]) -> torch.Tensor:
    """Rearrange the nine 3x3 blocks of the field: block k of the result is block perm[k] of the input."""
    blocks = [field[:, :, 3 * (k // 3) : 3 * (k // 3) + 3, 3 * (k % 3) : 3 * (k % 3) + 3] for k in range(9)]
    rows = [torch.cat([blocks[perm[3 * r + c]] for c in range(3)], dim=3) for r in range(3)]
    return torch.cat(rows, dim=2)


def test_tirl_pe_ignores_patch_order_and_tirl_does_not():
    perm = [4, 0, 8, 2, 6, 1, 3, 7, 5]
    field, prev, pos = _inputs(8)
    shuffled = _permute_patches(field, perm)
    assert not torch.equal(shuffled, field)
    pe = build_network("tirl_pe", seed=0)
    assert pe.pos_embed is None
    assert torch.allclose(pe(field, prev, pos), pe(shuffled, prev, pos), atol=1e-5)
    tirl = build_network("tirl", seed=0)
    assert not torch.allclose(tirl(field, prev, pos), tirl(shuffled, prev, pos), atol=1e-4)


@pytest.mark.parametrize("name", network_names())
def test_previous_action_and_position_are_inputs(name):
    net = build_network(name, seed=0)
    field, prev, pos = _inputs(4, channels=net.in_channels)
    q = net(field, prev, pos)
    assert not torch.allclose(q, net(field, prev.roll(1, dims=1), pos), atol=1e-6)
    assert not torch.allclose(q, net(field, prev, pos + 10), atol=1e-6)


def test_position_is_normalised_by_pos_scale():
    a = build_network("tirl", seed=0, pos_scale=80.0)
    b = build_network("tirl", seed=0, pos_scale=40.0)
    field, prev, pos = _inputs(3)
    assert torch.allclose(a(field, prev, pos * 2), b(field, prev, pos), atol=1e-6)


def test_config_validation_names_the_field():
    with pytest.raises(InputError, match="divisible by heads"):
        build_network("tirl", dim=30, heads=4)
    with pytest.raises(InputError, match="unknown field.*width"):
        make_config("res2", {"width": 3})
    with pytest.raises(InputError, match="depth must be a positive"):
        make_config("tirl", depth=0)
    cfg = make_config("tirl", TirlConfig(dim=32), heads=2)
    assert dataclasses.asdict(cfg)["dim"] == 32 and cfg.heads == 2
