"""The diffusion schedule and the windowed sampler, with small stand-in denoisers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from roshi_engine.geometry.torch_so3 import project_to_so3, so3_exp
from roshi_engine.pose.prior.config import small_config
from roshi_engine.pose.prior.layout import pack_x, x_dim
from roshi_engine.pose.prior.sampling import (SamplerConfig, blend_windows, project_rotations,
                                              sample, step_update, window_layout, window_weights)
from roshi_engine.pose.prior.schedule import (CLEAN, add_noise, alpha_bar_at, cosine_alpha_bar,
                                              sampling_timesteps)

CFG = small_config()
D = x_dim(CFG)


class CondModel(nn.Module):
    """Stand-in denoiser: x0 is a per-frame function of the conditioning only (identity rotations,
    betas/contacts from the head features), so every window agrees on every frame."""

    def __init__(self, use_x: bool = False) -> None:
        super().__init__()
        self.cfg = CFG
        self.x_dim = D
        self.use_x = use_x
        self.calls: list[tuple[int, ...]] = []

    def forward(self, x_t, t, cond, mask=None):
        self.calls.append(tuple(x_t.shape))
        B, T, _ = x_t.shape
        betas = cond[..., :16] * 0.1
        R = torch.eye(3).expand(B, T, 21, 3, 3)
        contacts = cond[..., 12:13].expand(B, T, 21) + (0.01 * x_t[..., :21] if self.use_x else 0)
        return pack_x(betas, R, contacts, CFG)


def _cond(T: int, seed: int = 0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return torch.randn(T, 22, generator=g)


# ------------------------------------------------------------------------------------------
# schedule


def test_cosine_alpha_bar_matches_the_closed_form() -> None:
    ab = cosine_alpha_bar()
    assert ab.shape == (1000,) and ab.dtype == torch.float64
    assert torch.all(ab[1:] < ab[:-1])
    s = 0.008
    f = lambda u: math.cos((u + s) / (1 + s) * math.pi / 2) ** 2  # noqa: E731
    for t in (0, 1, 10, 250, 500, 900, 980):  # before the 0.999 beta clip bites
        assert float(ab[t]) == pytest.approx(f((t + 1) / 1000) / f(0.0), rel=1e-9)
    assert 0 < float(ab[-1]) < 1e-6
    assert alpha_bar_at(ab, CLEAN) == 1.0


def test_sampling_timesteps_are_egoallos_quadratic_levels() -> None:
    ts = sampling_timesteps(30)
    assert len(ts) == 30
    # EgoAllo levels 1000, 29^2, ..., 2^2, 1 (1-based) -> minus one here
    assert ts == [999] + [i * i - 1 for i in range(29, 0, -1)]
    for n in (1, 2, 3, 7, 50, 1000):
        ts = sampling_timesteps(n)
        assert len(ts) == n and ts[0] == 999
        assert all(a > b for a, b in zip(ts, ts[1:])) and ts[-1] >= 0
    with pytest.raises(ValueError):
        sampling_timesteps(0)


def test_add_noise_is_the_forward_process() -> None:
    ab = cosine_alpha_bar()
    x0 = torch.ones(2, 3)
    eps = torch.full((2, 3), 2.0)
    xt = add_noise(x0, torch.tensor([0, 999]), ab, eps)
    for i, t in enumerate((0, 999)):
        a = float(ab[t])
        assert torch.allclose(xt[i], torch.full((3,), math.sqrt(a) + 2 * math.sqrt(1 - a)))


# ------------------------------------------------------------------------------------------
# windows


@pytest.mark.parametrize("T", [1, 5, 127, 128, 129, 200, 224, 225, 300, 1000])
def test_windows_cover_and_weights_sum_to_one(T: int) -> None:
    wins = window_layout(T, 128, 32)
    assert wins[0][0] == 0 and wins[-1][1] == T
    for (s0, e0), (s1, e1) in zip(wins, wins[1:]):
        assert e0 - s1 >= 32 and s1 > s0          # overlap of at least 32, moving forward
    assert all(e - s == min(T, 128) for s, e in wins)
    ws = window_weights(T, wins, 32, dtype=torch.float64)
    total = torch.zeros(T, dtype=torch.float64)
    for w, (s, e) in zip(ws, wins):
        assert w.shape == (e - s,) and torch.all(w >= 0) and torch.all(w <= 1)
        total[s:e] += w
    assert torch.allclose(total, torch.ones(T, dtype=torch.float64), atol=1e-12)


def test_ramp_is_linear_in_a_32_frame_overlap() -> None:
    wins = window_layout(224, 128, 32)        # exactly [(0, 128), (96, 224)]
    assert wins == [(0, 128), (96, 224)]
    w0, w1 = window_weights(224, wins, 32, dtype=torch.float64)
    ramp = torch.arange(1, 33, dtype=torch.float64) / 33
    assert torch.allclose(w1[:32], ramp) and torch.allclose(w0[96:], ramp.flip(0))
    assert torch.all(w0[:96] == 1) and torch.all(w1[32:] == 1)


def test_blend_reproduces_a_constant_exactly() -> None:
    T = 300
    wins = window_layout(T)
    ws = window_weights(T, wins)
    c = torch.linspace(-3, 3, 7)
    out = blend_windows([c.expand(e - s, 7) for s, e in wins], wins, ws, T)
    assert torch.allclose(out, c.expand(T, 7), atol=1e-6)


# ------------------------------------------------------------------------------------------
# sampler


@pytest.mark.parametrize("T", [1, 20, 128, 300])
@pytest.mark.parametrize("scheme", ["ddim", "egoallo"])
def test_a_per_frame_prediction_is_reproduced_across_windows(T: int, scheme: str) -> None:
    cond = _cond(T)
    model = CondModel()
    x = sample(model, cond, SamplerConfig(steps=3, scheme=scheme, window_batch=2), seed=1)
    assert x.shape == (T, D)
    # windows of 128 (or the whole take) batched by 2
    assert all(s[1] == min(T, 128) and s[0] <= 2 for s in model.calls)
    expect = model(torch.zeros(1, T, D), torch.zeros(1, dtype=torch.int64), cond[None])[0]
    assert torch.allclose(x, expect, atol=1e-5)


def test_step_update_ddim_recovers_the_next_level() -> None:
    ab = cosine_alpha_bar()
    g = torch.Generator().manual_seed(0)
    x0 = torch.randn(5, 4, generator=g)
    eps = torch.randn(5, 4, generator=g)
    t, tn = 840, 783
    xt = math.sqrt(ab[t]) * x0 + math.sqrt(1 - ab[t]) * eps
    xn = step_update(xt, x0, t, tn, ab, scheme="ddim")
    assert torch.allclose(xn, math.sqrt(ab[tn]) * x0 + math.sqrt(1 - ab[tn]) * eps, atol=1e-5)
    assert torch.equal(step_update(xt, x0, 0, CLEAN, ab), x0)
    # EgoAllo's rule without noise (sigma_scale 0) is a convex-ish mix of x0 and x_t
    xe = step_update(xt, x0, t, tn, ab, scheme="egoallo", sigma_scale=0.0)
    expect = (math.sqrt(ab[tn]) * x0 + math.sqrt(1 - ab[tn]) * (xt - math.sqrt(ab[t]) * x0)
              / math.sqrt(1 - ab[t] + 0.1))
    assert torch.allclose(xe, expect, atol=1e-6)


def test_seeded_and_noise_dependent() -> None:
    cond = _cond(40)
    cfg = SamplerConfig(steps=2)
    a = sample(CondModel(use_x=True), cond, cfg, seed=3)
    b = sample(CondModel(use_x=True), cond, cfg, seed=3)
    c = sample(CondModel(use_x=True), cond, cfg, seed=4)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)


def test_guidance_hooks_progress_and_cancel() -> None:
    cond = _cond(200)
    seen_steps, fractions = [], []

    def inner(x0, step):
        seen_steps.append(step)
        return x0 + 1.0

    def post(x):
        return x * 0.0 + 7.0

    x = sample(CondModel(), cond, SamplerConfig(steps=3, window_batch=1), guide_inner=inner,
               guide_post=post, progress=lambda f, m: fractions.append(f))
    assert seen_steps == [0, 1, 2]
    assert torch.all(x == 7.0)
    assert fractions == sorted(fractions) and fractions[-1] == 1.0 and len(fractions) >= 3 * 2

    class Stop(Exception):
        pass

    calls = []

    def check():
        calls.append(1)
        if len(calls) > 2:
            raise Stop

    with pytest.raises(Stop):
        sample(CondModel(), cond, SamplerConfig(steps=3, window_batch=1), check_cancel=check)


def test_fast_projection_matches_svd() -> None:
    g = torch.Generator().manual_seed(0)
    R = so3_exp(torch.randn(200, 21, 3, generator=g))
    M = R + 0.3 * torch.randn(200, 21, 3, 3, generator=g)
    M[0, 0] = -M[0, 0]                      # det < 0: the SVD path
    M[0, 1] = 0.0                           # singular
    P = project_rotations(M)
    Q = project_to_so3(M)
    assert torch.allclose(P, Q, atol=1e-4)
    assert torch.allclose(P.transpose(-1, -2) @ P, torch.eye(3).expand_as(P), atol=1e-5)
    assert torch.all(torch.linalg.det(P) > 0.999)
    assert torch.allclose(project_rotations(R), R, atol=1e-5)


def test_bad_config() -> None:
    with pytest.raises(ValueError):
        SamplerConfig(window=32, overlap=32)
    with pytest.raises(ValueError):
        SamplerConfig(scheme="ddpm")
    with pytest.raises(ValueError):
        sample(CondModel(), torch.zeros(0, 22))
    assert np.isfinite(float(step_update(torch.zeros(1), torch.zeros(1), 999, 840,
                                         cosine_alpha_bar(), noise=torch.zeros(1))))
