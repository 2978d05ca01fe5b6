"""The per-frame state vector x0 the prior denoises (EgoAllo's `EgoDenoiseTraj` packing).

Per frame, concatenated in this order (float32):
- betas (16): SMPL-H shape coefficients (zeros for roshi's default skeleton);
- body rotations (21 * 9): local joint rotation matrices of joints 1..21, row-major;
- contacts (21): contact "probabilities" of joints 1..21 (trained on 0/1 labels);
- hand rotations (30 * 9), only when `cfg.include_hands`: SMPL-H hand joints, row-major.
So x_dim = 226 without hands, 496 with.
"""

from __future__ import annotations

import torch

from roshi_engine.geometry.torch_so3 import project_to_so3

__all__ = ["MODALITY_DIMS", "modality_dims", "x_dim", "pack_x", "unpack_x"]

MODALITY_DIMS: dict[str, int] = {"betas": 16, "body_rotmats": 21 * 9, "contacts": 21,
                                 "hand_rotmats": 30 * 9}
"""Width of each modality (EgoAllo's names; these are also the encoder/decoder keys)."""


def modality_dims(cfg) -> dict[str, int]:
    """The modalities of `cfg`, in packing order, with their widths."""
    names = ("betas", "body_rotmats", "contacts") + (("hand_rotmats",) if cfg.include_hands else ())
    return {k: MODALITY_DIMS[k] for k in names}


def x_dim(cfg) -> int:
    """16 + 21*9 + 21 (+ 30*9 with hands): 226 or 496."""
    return sum(modality_dims(cfg).values())


def pack_x(betas: torch.Tensor, R_local: torch.Tensor, contacts: torch.Tensor, cfg,
           hands: torch.Tensor | None = None) -> torch.Tensor:
    """(B, T, x_dim) from betas (B, T, 16) (or (B, 1, 16), broadcast over T), R_local
    (B, T, 21, 3, 3), contacts (B, T, 21) and, with hands, hands (B, T, 30, 3, 3) (zeros =
    identity when None)."""
    *lead, T, J, _, _ = R_local.shape
    if J != 21:
        raise ValueError(f"R_local must have 21 joints, got {J}")
    betas = betas.expand(*lead, T, 16)
    parts = [betas, R_local.reshape(*lead, T, 21 * 9), contacts.reshape(*lead, T, 21)]
    if cfg.include_hands:
        if hands is None:
            hands = torch.eye(3, dtype=R_local.dtype, device=R_local.device).expand(*lead, T, 30, 3, 3)
        parts.append(hands.reshape(*lead, T, 30 * 9))
    return torch.cat([p.to(R_local.dtype) for p in parts], dim=-1)


def unpack_x(x: torch.Tensor, cfg, *, project: bool = True) -> dict[str, torch.Tensor]:
    """Split (B, T, x_dim) into {"betas" (B,T,16), "R_local" (B,T,21,3,3), "contacts" (B,T,21),
    "hands" (B,T,30,3,3) with hands}. With `project` (default) rotation matrices are projected to
    SO(3) by SVD (nearest rotation, det +1)."""
    dims = modality_dims(cfg)
    if x.shape[-1] != sum(dims.values()):
        raise ValueError(f"x has width {x.shape[-1]}, expected {sum(dims.values())}")
    parts = dict(zip(dims, torch.split(x, list(dims.values()), dim=-1)))
    lead = x.shape[:-1]
    R = parts["body_rotmats"].reshape(*lead, 21, 3, 3)
    out = {"betas": parts["betas"], "R_local": project_to_so3(R) if project else R,
           "contacts": parts["contacts"]}
    if cfg.include_hands:
        H = parts["hand_rotmats"].reshape(*lead, 30, 3, 3)
        out["hands"] = project_to_so3(H) if project else H
    return out
