"""The diffusion noise schedule of the motion prior (EgoAllo's cosine schedule, T = 1000).

Noise levels are integers t in [0, 1000) (the index the denoiser embeds). Forward process:
`x_t = sqrt(alpha_bar[t]) x0 + sqrt(1 - alpha_bar[t]) eps`, eps ~ N(0, I).

EgoAllo (brentyi/egoallo `sampling.CosineNoiseScheduleConstants`) counts levels 1..1000 with an
extra alpha_bar = 1 at level 0 (the clean state) and embeds level-1; roshi's level t is EgoAllo's
t + 1, so `cosine_alpha_bar()[t]` equals EgoAllo's `alpha_bar_t[t + 1]` and the same embedding row
is used. "Clean" (alpha_bar = 1) is level -1 here (`CLEAN`).

The cosine schedule (Nichol & Dhariwal, s = 0.008): f(u) = cos((u + s) / (1 + s) * pi / 2)^2,
beta_t = clip(1 - f(t/T) / f((t-1)/T), 0, 0.999), alpha_bar = cumprod(1 - beta), in float64.

Sampling steps (`sampling_timesteps`): EgoAllo's quadratic DDIM spacing; for 30 steps exactly its
levels 1000, 841, 784, ..., 4, 1 (EgoAllo numbering; 999, 840, ..., 3, 0 here), each step going to
the next level and the last one to the clean state.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "NUM_LEVELS",
    "CLEAN",
    "cosine_alpha_bar",
    "alpha_bar_at",
    "sampling_timesteps",
    "add_noise",
]

NUM_LEVELS: int = 1000
"""Diffusion steps T (noise levels 0..999)."""

CLEAN: int = -1
"""Pseudo-level of the clean state (alpha_bar = 1), the target of the last sampling step."""


def cosine_alpha_bar(num_steps: int = NUM_LEVELS, s: float = 0.008) -> torch.Tensor:
    """(num_steps,) float64 cumulative alpha_bar of the cosine schedule; entry t = level t."""
    if num_steps < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    u = torch.linspace(0.0, 1.0, num_steps + 1, dtype=torch.float64)
    f = torch.cos((u + s) / (1.0 + s) * math.pi * 0.5) ** 2
    f = f / f[0]
    betas = torch.clip(1.0 - f[1:] / f[:-1], 0.0, 0.999)
    return torch.cumprod(1.0 - betas, dim=0)


def alpha_bar_at(alpha_bar: torch.Tensor, t: int) -> float:
    """alpha_bar of level `t` as a float; 1.0 for `CLEAN` (t < 0)."""
    return 1.0 if t < 0 else float(alpha_bar[t])


def sampling_timesteps(n: int = 30, num_steps: int = NUM_LEVELS) -> list[int]:
    """The `n` noise levels a sampler visits, descending from num_steps - 1 (then: clean).

    n = 30 with T = 1000 is exactly EgoAllo's `quadratic_ts` (levels i^2 for i = 1..30, the top one
    replaced by T; minus one for roshi's numbering). Other n: quadratic spacing
    round(T (i / n)^2), i = 1..n, made strictly increasing (n <= T)."""
    if not 1 <= n <= num_steps:
        raise ValueError(f"number of sampling steps must be in 1..{num_steps}, got {n}")
    if n == 30 and num_steps == 1000:
        levels = [i * i for i in range(1, n)] + [num_steps]
    else:
        levels = []
        for i in range(1, n + 1):
            v = max(1, int(round(num_steps * (i / n) ** 2)))
            if levels and v <= levels[-1]:
                v = levels[-1] + 1
            levels.append(v)
        # push back down from the top if the monotone fix overshot T
        levels[-1] = num_steps
        for i in range(n - 2, -1, -1):
            if levels[i] >= levels[i + 1]:
                levels[i] = levels[i + 1] - 1
    return [v - 1 for v in reversed(levels)]


def add_noise(x0: torch.Tensor, t: torch.Tensor, alpha_bar: torch.Tensor,
              noise: torch.Tensor | None = None) -> torch.Tensor:
    """The forward process: x_t (B, ...) from x0 (B, ...), levels t (B,) int64 and alpha_bar
    (`cosine_alpha_bar()`); `noise` defaults to standard normal (the training helper's q-sample)."""
    if noise is None:
        noise = torch.randn_like(x0)
    ab = alpha_bar.to(device=x0.device)[t.long()].to(x0.dtype)
    ab = ab.reshape(ab.shape + (1,) * (x0.ndim - 1))
    return ab.sqrt() * x0 + (1.0 - ab).sqrt() * noise
