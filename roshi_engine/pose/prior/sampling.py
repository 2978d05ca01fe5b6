"""Diffusion sampling of a whole take with the x0-predicting prior (EgoAllo's sampler).

`sample(model, cond, config, ...)` draws x (T, x_dim) (`layout`) for a take of any length T from
its head conditioning cond (T, 22) (`conditioning.cpf_conditioning` over the whole take, so each
window's first frame keeps its true relative motion):

1. x_T ~ N(0, I) for every frame (seeded `torch.Generator`, drawn on the CPU, so a seed gives
   the same noise on any device).
2. For each of the `steps` noise levels t (`schedule.sampling_timesteps`, EgoAllo's quadratic
   spacing: 999, 840, 783, ..., 3, 0 for 30 steps):
   - the take is cut into windows of `window` frames (128) overlapping by at least `overlap`
     (32) frames: starts 0, window - overlap, ..., the last window ending at T (a take no longer
     than a window is one window of its own length); windows are denoised in batches;
   - overlapping predictions are blended with ramp weights (`window_weights`): inside an
     overlap the earlier window fades out linearly over `overlap` frames while the later one
     fades in, the weights summing to 1 on every frame (no ramp at the take's ends);
   - rotation blocks are projected to SO(3) (nearest rotation, `project_rotations`), then the
     caller's guidance (`guide_inner`)
     may change the prediction x0;
   - update to the next level. Scheme "egoallo" (default; EgoAllo's `run_sampling_with_stitching`):
       x <- sqrt(ab_n) x0 + sqrt(max(0, 1 - ab_n - s^2)) (x - sqrt(ab_t) x0) / sqrt(1 - ab_t + 0.1)
            + s z,
     s = 0.8 sqrt((1 - ab_{t-1}) / (1 - ab_t) (1 - ab_t / ab_{t-1})) (`sigma_scale` = 0.8),
     z ~ N(0, I);
     scheme "ddim": deterministic DDIM (eta 0), x <- sqrt(ab_n) x0 + sqrt(1 - ab_n) eps_hat with
     eps_hat = (x - sqrt(ab_t) x0) / sqrt(1 - ab_t). The last step returns x0 itself.
3. `guide_post` may refine the final sample (EgoAllo: 20 more guidance iterations).

Memory: the state, the blended prediction and the conditioning of the whole take
(~3 x T x x_dim floats: 2.4 MB per minute at 30 fps without hands) plus one batch of windows'
activations; no autograd graph is kept (`torch.no_grad`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import torch

from roshi_engine.geometry.torch_so3 import project_to_so3
from roshi_engine.pose.prior.layout import pack_x, unpack_x
from roshi_engine.pose.prior.schedule import (CLEAN, alpha_bar_at, cosine_alpha_bar,
                                              sampling_timesteps)

__all__ = [
    "SamplerConfig",
    "window_layout",
    "window_weights",
    "blend_windows",
    "project_rotations",
    "project_x",
    "step_update",
    "sample",
]


@dataclass(frozen=True)
class SamplerConfig:
    """Sampling settings (EgoAllo's defaults)."""

    steps: int = 30
    """Number of denoising steps (noise levels visited)."""
    window: int = 128
    """Frames per denoiser call."""
    overlap: int = 32
    """Minimum overlap of consecutive windows (frames), also the blending ramp length."""
    scheme: Literal["egoallo", "ddim"] = "egoallo"
    """Update rule between steps (module docstring)."""
    sigma_scale: float = 0.8
    """Stochasticity of the "egoallo" scheme (EgoAllo: 0.8; 0 = deterministic)."""
    window_batch: int = 4
    """Windows per denoiser call."""

    def __post_init__(self) -> None:
        if self.steps < 1:
            raise ValueError(f"steps must be >= 1, got {self.steps}")
        if self.window < 2 or not 0 <= self.overlap < self.window:
            raise ValueError(f"need window >= 2 and 0 <= overlap < window, got {self.window}, "
                             f"{self.overlap}")
        if self.scheme not in ("egoallo", "ddim"):
            raise ValueError(f"scheme must be 'egoallo' or 'ddim', got {self.scheme!r}")
        if self.window_batch < 1:
            raise ValueError(f"window_batch must be >= 1, got {self.window_batch}")


def window_layout(T: int, window: int = 128, overlap: int = 32) -> list[tuple[int, int]]:
    """[(start, end)] windows covering frames 0..T-1: one window when T <= window, else starts
    0, s, 2s, ... (s = window - overlap) while a full window fits, the last one ending at T."""
    if T <= 0:
        return []
    if T <= window:
        return [(0, T)]
    stride = window - overlap
    out = []
    s = 0
    while s + window < T:
        out.append((s, s + window))
        s += stride
    out.append((T - window, T))
    return out


def window_weights(T: int, windows: list[tuple[int, int]], overlap: int = 32,
                   dtype: torch.dtype = torch.float32) -> list[torch.Tensor]:
    """Blending weight (end - start,) of each window, normalised so that the weights of the
    windows covering a frame sum to 1. Raw weight: a linear ramp (i + 1) / (overlap + 1) over
    the first `overlap` frames of every window but the first, the mirror ramp at the end of
    every window but the last, 1 elsewhere."""
    raw = []
    total = torch.zeros(T, dtype=torch.float64)
    for k, (s, e) in enumerate(windows):
        n = e - s
        i = torch.arange(n, dtype=torch.float64)
        w = torch.ones(n, dtype=torch.float64)
        if overlap > 0:
            if k > 0:
                w = torch.minimum(w, (i + 1) / (overlap + 1))
            if k < len(windows) - 1:
                w = torch.minimum(w, (n - i) / (overlap + 1))
        raw.append(w)
        total[s:e] += w
    return [(w / total[s:e]).to(dtype) for w, (s, e) in zip(raw, windows)]


def blend_windows(outputs: list[torch.Tensor], windows: list[tuple[int, int]],
                  weights: list[torch.Tensor], T: int) -> torch.Tensor:
    """(T, D) weighted sum of per-window outputs (n_k, D) (weights from `window_weights`)."""
    out = outputs[0].new_zeros((T, outputs[0].shape[-1]))
    for y, (s, e), w in zip(outputs, windows, weights):
        out[s:e] += y * w.to(y.device, y.dtype)[:, None]
    return out


def project_rotations(M: torch.Tensor, iters: int = 5) -> torch.Tensor:
    """Nearest rotation to each (..., 3, 3) matrix: the orthogonal polar factor by scaled Newton
    iterations X <- (g X + X^-T / g) / 2, g = |det X|^(-1/3) (X^-T from the cofactors), which
    equals the SVD projection (`geometry.torch_so3.project_to_so3`) to float precision when
    det M > 0 and is ~4x faster on CPU; matrices with det M <= 0 (or not converged) take the SVD
    path."""
    X = M
    for _ in range(iters):
        a, b, c = X[..., :, 0], X[..., :, 1], X[..., :, 2]
        bc = torch.cross(b, c, dim=-1)
        cof = torch.stack([bc, torch.cross(c, a, dim=-1), torch.cross(a, b, dim=-1)], dim=-1)
        det = (a * bc).sum(-1)[..., None, None]
        g = det.abs().clamp_min(1e-12) ** (-1.0 / 3.0)
        X = 0.5 * (g * X + cof / (det * g))
    eye = torch.eye(3, dtype=M.dtype, device=M.device)
    a, b, c = M[..., :, 0], M[..., :, 1], M[..., :, 2]
    det_m = (a * torch.cross(b, c, dim=-1)).sum(-1)
    err = (X.transpose(-1, -2) @ X - eye).abs().amax(dim=(-1, -2))
    bad = (det_m <= 0) | ~(err < 1e-4)
    if bool(bad.any()):
        X = X.clone()
        X[bad] = project_to_so3(M[bad])
    return X


def project_x(x0: torch.Tensor, cfg, chunk: int = 4096) -> torch.Tensor:
    """x0 (T, x_dim) with its rotation blocks projected to SO(3) (`project_rotations`),
    `chunk` frames at a time (bounded temporaries)."""
    out = torch.empty_like(x0)
    for a in range(0, x0.shape[0], chunk):
        parts = unpack_x(x0[None, a:a + chunk], cfg, project=False)
        hands = parts.get("hands")
        out[a:a + chunk] = pack_x(parts["betas"], project_rotations(parts["R_local"]),
                                  parts["contacts"], cfg,
                                  hands=None if hands is None else project_rotations(hands))[0]
    return out


def step_update(x_t: torch.Tensor, x0: torch.Tensor, t: int, t_next: int,
                alpha_bar: torch.Tensor, *, scheme: str = "egoallo", sigma_scale: float = 0.8,
                noise: torch.Tensor | None = None) -> torch.Tensor:
    """x at level `t_next` (`schedule.CLEAN` for the end: returns x0) from x_t at level t and the
    (guided) prediction x0 (module docstring)."""
    if t_next == CLEAN:
        return x0
    ab_t = alpha_bar_at(alpha_bar, t)
    ab_n = alpha_bar_at(alpha_bar, t_next)
    if scheme == "ddim":
        eps = (x_t - math.sqrt(ab_t) * x0) / math.sqrt(max(1.0 - ab_t, 1e-12))
        return math.sqrt(ab_n) * x0 + math.sqrt(max(1.0 - ab_n, 0.0)) * eps
    ab_p = alpha_bar_at(alpha_bar, t - 1)
    sigma = sigma_scale * math.sqrt(max((1.0 - ab_p) / max(1.0 - ab_t, 1e-12) * (1.0 - ab_t / ab_p),
                                        0.0))
    out = (math.sqrt(ab_n) * x0
           + math.sqrt(max(1.0 - ab_n - sigma * sigma, 0.0))
           * (x_t - math.sqrt(ab_t) * x0) / math.sqrt(1.0 - ab_t + 0.1))
    if sigma > 0:
        if noise is None:
            noise = torch.randn_like(x0)
        out = out + sigma * noise
    return out


def sample(model: torch.nn.Module, cond: torch.Tensor, config: SamplerConfig = SamplerConfig(), *,
           seed: int = 0, guide_inner: Callable[[torch.Tensor, int], torch.Tensor] | None = None,
           guide_post: Callable[[torch.Tensor], torch.Tensor] | None = None,
           progress: Callable[[float, str], None] | None = None,
           check_cancel: Callable[[], None] | None = None) -> torch.Tensor:
    """Sample x (T, x_dim) for the conditioning cond (T, 22) (module docstring).

    model: a `Denoiser` (its `cfg` and `x_dim`), on cond's device. guide_inner(x0, step) gets the
    projected prediction (T, x_dim) after step `step` (0-based) and returns the one to use;
    guide_post(x) refines the result. progress(fraction, message) is called after every batch
    of windows; check_cancel() (raising to stop) before every batch."""
    if cond.ndim != 2 or cond.shape[-1] != 22:
        raise ValueError(f"cond must be (T, 22), got {tuple(cond.shape)}")
    T = int(cond.shape[0])
    if T == 0:
        raise ValueError("cannot sample an empty take")
    cfg = model.cfg
    D = int(model.x_dim)
    dev = cond.device
    gen = torch.Generator(device="cpu").manual_seed(int(seed))

    def randn(*shape: int) -> torch.Tensor:
        return torch.randn(shape, generator=gen, dtype=torch.float32).to(dev)

    alpha_bar = cosine_alpha_bar()
    levels = sampling_timesteps(config.steps)
    windows = window_layout(T, config.window, config.overlap)
    weights = [w.to(dev) for w in window_weights(T, windows, config.overlap)]
    batches = [list(range(i, min(i + config.window_batch, len(windows))))
               for i in range(0, len(windows), config.window_batch)]
    units = len(levels) * len(batches) + (len(batches) if guide_post is not None else 0)
    done = 0
    x = randn(T, D)
    cond = cond.to(torch.float32)
    was_training = model.training
    model.eval()
    try:
        for si, t in enumerate(levels):
            t_next = levels[si + 1] if si + 1 < len(levels) else CLEAN
            x0 = torch.zeros_like(x)
            with torch.no_grad():
                for bi, batch in enumerate(batches):
                    if check_cancel is not None:
                        check_cancel()
                    xs = torch.stack([x[windows[k][0]:windows[k][1]] for k in batch])
                    cs = torch.stack([cond[windows[k][0]:windows[k][1]] for k in batch])
                    tt = torch.full((len(batch),), t, dtype=torch.int64, device=dev)
                    y = model(xs, tt, cs)
                    for row, k in enumerate(batch):
                        s, e = windows[k]
                        x0[s:e] += y[row] * weights[k][:, None]
                    done += 1
                    if progress is not None:
                        progress(done / units, f"step {si + 1}/{len(levels)}, windows "
                                               f"{batch[-1] + 1}/{len(windows)}")
                x0 = project_x(x0, cfg)
            if guide_inner is not None:
                x0 = guide_inner(x0, si)
            noise = randn(T, D) if (config.scheme == "egoallo" and t_next != CLEAN) else None
            x = step_update(x, x0, t, t_next, alpha_bar, scheme=config.scheme,
                            sigma_scale=config.sigma_scale, noise=noise)
        if guide_post is not None:
            if check_cancel is not None:
                check_cancel()
            x = guide_post(x)
            if progress is not None:
                progress(1.0, "final guidance")
    finally:
        model.train(was_training)
    return x
