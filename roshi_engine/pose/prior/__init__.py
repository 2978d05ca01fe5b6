"""The motion prior: an EgoAllo-style diffusion denoiser of body motion conditioned on the head (CPF)
trajectory.

Modules (docs/prior.md):
- `config`: `DenoiserConfig`, `egoallo_config()` (the published ~50 M model), `small_config()`
  (roshi's CPU-trainable ~2.4 M prior).
- `layout`: the per-frame state vector x (betas, 21 local rotation matrices, 21 contacts, [hands]).
- `conditioning`: the 22 per-frame head features (`cpf_conditioning`) and their Fourier encoding.
- `denoiser`: `Denoiser`, the x0-predicting transformer (EgoAllo's state-dict names).
- `checkpoint`: `load_prior` / `save_prior` (roshi priors and EgoAllo checkpoint folders).
- `data`, `train`: training from BVH mocap (`roshi prior train`).
- `schedule`, `sampling`, `guidance`: the diffusion sampler (another module family).

Names are imported lazily so that `import roshi_engine.pose.prior` stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "DenoiserConfig": "roshi_engine.pose.prior.config",
    "egoallo_config": "roshi_engine.pose.prior.config",
    "small_config": "roshi_engine.pose.prior.config",
    "x_dim": "roshi_engine.pose.prior.layout",
    "pack_x": "roshi_engine.pose.prior.layout",
    "unpack_x": "roshi_engine.pose.prior.layout",
    "cpf_conditioning": "roshi_engine.pose.prior.conditioning",
    "Denoiser": "roshi_engine.pose.prior.denoiser",
    "Prior": "roshi_engine.pose.prior.checkpoint",
    "load_prior": "roshi_engine.pose.prior.checkpoint",
    "save_prior": "roshi_engine.pose.prior.checkpoint",
    "SHIPPED_PRIOR_DIR": "roshi_engine.pose.prior.checkpoint",
    "train_prior": "roshi_engine.pose.prior.train",
    "TrainConfig": "roshi_engine.pose.prior.train",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'roshi_engine.pose.prior' has no attribute {name!r}")
