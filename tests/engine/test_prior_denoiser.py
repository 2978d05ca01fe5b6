"""The motion-prior denoiser: configs, state-dict layout (EgoAllo), layout, conditioning, RoPE, masks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from roshi_engine.geometry.so3 import random_quat
from roshi_engine.pose.prior.conditioning import cpf_conditioning, fourier_encode
from roshi_engine.pose.prior.config import (DenoiserConfig, config_by_name, egoallo_config,
                                            small_config)
from roshi_engine.pose.prior.denoiser import Denoiser, RotaryEmbedding, count_parameters
from roshi_engine.pose.prior.layout import pack_x, unpack_x, x_dim

torch.set_num_threads(1)

LAYOUT = Path(__file__).parent / "data" / "egoallo_state_dict_layout.json"


def tiny_config(**kw) -> DenoiserConfig:
    base = dict(d_latent=32, d_feedforward=64, num_heads=4, encoder_layers=1, decoder_layers=2,
                include_hands=False, d_noise_emb=16, name="tiny")
    base.update(kw)
    return DenoiserConfig(**base)


def test_egoallo_state_dict_matches_published_layout() -> None:
    doc = json.loads(LAYOUT.read_text())
    model = Denoiser(egoallo_config())
    got = [[k, list(v.shape)] for k, v in model.state_dict().items()]
    want = doc["keys"]
    assert {k for k, _ in got} == {k for k, _ in want}
    assert dict(map(tuple, [(k, tuple(s)) for k, s in got])) == {k: tuple(s) for k, s in want}
    assert got == want  # same order too
    assert count_parameters(model) == doc["num_parameters"] == 50_447_088


def test_small_config_size_and_names() -> None:
    cfg = small_config()
    n = count_parameters(Denoiser(cfg))
    assert 2e6 <= n <= 4e6
    assert not cfg.include_hands and x_dim(cfg) == 226
    assert x_dim(egoallo_config()) == 496
    assert config_by_name("small") == cfg and config_by_name("egoallo") == egoallo_config()
    with pytest.raises(ValueError):
        config_by_name("huge")
    assert DenoiserConfig.from_dict({**cfg.to_dict(), "unknown": 3}) == cfg
    assert egoallo_config().d_cond == 154


def test_forward_shapes_and_gradients() -> None:
    cfg = tiny_config()
    model = Denoiser(cfg)
    x = torch.randn(3, 10, model.x_dim)
    out = model(x, torch.tensor([0, 500, 999]), torch.randn(3, 10, 22))
    assert out.shape == x.shape and out.dtype == torch.float32
    out.pow(2).mean().backward()
    assert model.noise_emb.weight.grad is not None
    assert model.encoder_layers[0].rotary_emb.freqs.grad is None  # fixed, as in the library
    with pytest.raises(ValueError):
        model(x, torch.tensor([0, 1, 2]), torch.randn(3, 10, 21))


def test_noise_level_changes_output() -> None:
    model = Denoiser(tiny_config()).eval()
    x, c = torch.randn(1, 8, model.x_dim), torch.randn(1, 8, 22)
    a = model(x, torch.tensor([3]), c)
    b = model(x, torch.tensor([700]), c)
    assert not torch.allclose(a, b)


def test_mask_hides_padded_frames() -> None:
    torch.manual_seed(0)
    model = Denoiser(tiny_config()).eval()
    x, c = torch.randn(1, 12, model.x_dim), torch.randn(1, 12, 22)
    mask = torch.ones(1, 12, dtype=torch.bool)
    mask[:, 8:] = False
    x2, c2 = x.clone(), c.clone()
    x2[:, 8:] += 5.0
    c2[:, 8:] -= 3.0
    a = model(x, torch.tensor([10]), c, mask)[:, :8]
    b = model(x2, torch.tensor([10]), c2, mask)[:, :8]
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    # without the mask the padded frames do leak in
    assert not torch.allclose(model(x, torch.tensor([10]), c)[:, :8],
                              model(x2, torch.tensor([10]), c2)[:, :8])


def _rope_reference(x: torch.Tensor, theta: float) -> torch.Tensor:
    """rotary_embedding_torch's "lang" RoPE written out pair by pair: channels (2i, 2i+1) of the
    token at position p rotate by p * theta^(-2i/dim)."""
    n, dim = x.shape[-2], x.shape[-1]
    out = x.clone()
    for p in range(n):
        for i in range(dim // 2):
            ang = p * theta ** (-2 * i / dim)
            a, b = x[..., p, 2 * i], x[..., p, 2 * i + 1]
            out[..., p, 2 * i] = a * math.cos(ang) - b * math.sin(ang)
            out[..., p, 2 * i + 1] = b * math.cos(ang) + a * math.sin(ang)
    return out


def test_rope_matches_interleaved_reference() -> None:
    rope = RotaryEmbedding(8, 1e4)
    assert rope.freqs.shape == (4,)
    x = torch.randn(2, 3, 5, 8, dtype=torch.float64)
    cos, sin = rope.cos_sin(5, torch.float64, x.device)
    torch.testing.assert_close(RotaryEmbedding.rotate(x, cos, sin), _rope_reference(x, 1e4))


def test_pack_unpack_round_trip() -> None:
    rng = np.random.default_rng(0)
    from roshi_engine.geometry.so3 import quat_to_matrix
    R = torch.from_numpy(quat_to_matrix(random_quat(rng, (2, 4, 21))).astype(np.float32))
    betas = torch.randn(2, 1, 16)
    contacts = torch.rand(2, 4, 21)
    for cfg in (small_config(), egoallo_config()):
        x = pack_x(betas, R, contacts, cfg)
        assert x.shape == (2, 4, x_dim(cfg))
        u = unpack_x(x, cfg)
        torch.testing.assert_close(u["R_local"], R, atol=1e-5, rtol=0)
        torch.testing.assert_close(u["contacts"], contacts)
        torch.testing.assert_close(u["betas"], betas.expand(2, 4, 16))
        if cfg.include_hands:
            torch.testing.assert_close(u["hands"], torch.eye(3).expand(2, 4, 30, 3, 3), atol=1e-5, rtol=0)
    # unpack projects noisy matrices onto SO(3)
    noisy = pack_x(betas, R + 0.1 * torch.randn_like(R), contacts, small_config())
    Rp = unpack_x(noisy, small_config())["R_local"]
    torch.testing.assert_close(Rp @ Rp.transpose(-1, -2), torch.eye(3).expand_as(Rp), atol=1e-4, rtol=0)
    assert torch.all(torch.linalg.det(Rp) > 0.99)


def _random_traj(T: int, seed: int = 0) -> torch.Tensor:
    rng = np.random.default_rng(seed)
    q = random_quat(rng, (1, T))
    p = rng.normal(size=(1, T, 3)) * 0.1 + np.array([1.0, 2.0, 1.6])
    return torch.from_numpy(np.concatenate([q, p], -1))


def test_conditioning_first_frame_height_and_invariance() -> None:
    from roshi_engine.geometry.so3 import quat_multiply, yaw_quat
    T = _random_traj(6)
    c = cpf_conditioning(T, torch.tensor([0.2], dtype=torch.float64))
    assert c.shape == (1, 6, 22)
    torch.testing.assert_close(c[0, 0, :12], torch.tensor(
        [1.0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0], dtype=torch.float64))
    torch.testing.assert_close(c[0, :, 12], T[0, :, 6] - 0.2)
    # a world yaw + horizontal shift changes nothing
    qz = torch.from_numpy(yaw_quat(np.array(0.9)))
    T2 = T.clone()
    T2[..., :4] = torch.from_numpy(quat_multiply(qz.numpy(), T[..., :4].numpy()))
    Rz = torch.tensor([[math.cos(0.9), -math.sin(0.9), 0], [math.sin(0.9), math.cos(0.9), 0],
                       [0, 0, 1]], dtype=torch.float64)
    T2[..., 4:] = T[..., 4:] @ Rz.T + torch.tensor([3.0, -2.0, 0.0], dtype=torch.float64)
    c2 = cpf_conditioning(T2, torch.tensor([0.2], dtype=torch.float64))
    torch.testing.assert_close(c, c2, atol=1e-9, rtol=0)
    # heading removed: the canonical forward axis has no world-y component and points along +x
    Rc = c[0, :, 13:].reshape(6, 3, 3)
    assert torch.allclose(Rc[:, 1, 2], torch.zeros(6, dtype=torch.float64), atol=1e-9)
    assert torch.all(Rc[:, 0, 2] >= -1e-9)


def test_conditioning_relative_motion_translation() -> None:
    T = torch.zeros(1, 3, 7)
    T[..., 0] = 1.0
    T[0, :, 4] = torch.tensor([0.0, 0.1, 0.3])   # moving along world x, CPF = world frame
    c = cpf_conditioning(T, 0.0)
    torch.testing.assert_close(c[0, 1:, 3], torch.tensor([0.1, 0.2]))   # row 0, column 3 = tx


def test_fourier_layout_matches_egoallo() -> None:
    x = torch.randn(2, 5, 22)
    f = fourier_encode(x, 3)
    assert f.shape == (2, 5, 154)
    torch.testing.assert_close(f[..., :22], x)
    # sin block: channel-major (c0k0, c0k1, c0k2, c1k0, ...), then cos block in the same order
    torch.testing.assert_close(f[..., 22 + 3 * 4 + 2], torch.sin(4.0 * x[..., 4]))
    torch.testing.assert_close(f[..., 22 + 66 + 3 * 7 + 1], torch.cos(2.0 * x[..., 7]), atol=1e-6, rtol=0)
