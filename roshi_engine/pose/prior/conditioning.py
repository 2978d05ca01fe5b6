"""Head-trajectory conditioning of the prior (EgoAllo's `cond_param="ours"`).

Per frame t (22 numbers, float32):
- [0:12]  the relative CPF motion T_cpf(t-1)^-1 T_cpf(t) as its 3x4 matrix [R | p], row-major
          (frame 0: the identity motion);
- [12]    the CPF height above the floor, z_world_cpf(t) - floor_z (metres);
- [13:22] R_world_cpf(t) with its heading removed, row-major: Rz(-yaw) R_world_cpf, yaw =
          atan2 of the world XY components of the CPF's forward axis (+z of the CPF), so the
          result looks along world +x. Invariant to rotations about world Z and to XY shifts.
The denoiser Fourier-encodes these (`fourier_encode`) before its first linear layer.
"""

from __future__ import annotations

import math

import torch

from roshi_engine.geometry.torch_so3 import quat_to_matrix, yaw_matrix

__all__ = ["cpf_conditioning", "fourier_encode"]


def cpf_conditioning(T_world_cpf: torch.Tensor, floor_z: torch.Tensor | float) -> torch.Tensor:
    """(B, T, 22) conditioning from T_world_cpf (B, T, 7) wxyz+xyz and floor_z (B,) (or a float)."""
    if T_world_cpf.shape[-1] != 7 or T_world_cpf.ndim != 3:
        raise ValueError(f"T_world_cpf must be (B, T, 7), got {tuple(T_world_cpf.shape)}")
    B, T, _ = T_world_cpf.shape
    R = quat_to_matrix(T_world_cpf[..., :4])                     # (B, T, 3, 3)
    p = T_world_cpf[..., 4:]                                     # (B, T, 3)
    # relative motion: R_prev^T R, R_prev^T (p - p_prev); identity for frame 0
    R_prev = torch.cat([R[:, :1], R[:, :-1]], dim=1)
    p_prev = torch.cat([p[:, :1], p[:, :-1]], dim=1)
    R_rel = R_prev.transpose(-1, -2) @ R
    p_rel = (R_prev.transpose(-1, -2) @ (p - p_prev).unsqueeze(-1)).squeeze(-1)
    rel = torch.cat([R_rel, p_rel.unsqueeze(-1)], dim=-1).reshape(B, T, 12)
    floor = torch.as_tensor(floor_z, dtype=T_world_cpf.dtype, device=T_world_cpf.device)
    floor = floor.reshape(-1, 1).expand(B, 1) if floor.ndim else floor.expand(B, 1)
    height = p[..., 2] - floor                                    # (B, T)
    forward = R[..., :, 2]                                        # CPF +z in the world
    yaw = torch.atan2(forward[..., 1], forward[..., 0])
    R_canon = yaw_matrix(-yaw) @ R
    return torch.cat([rel, height.unsqueeze(-1), R_canon.reshape(B, T, 9)], dim=-1)


def fourier_encode(x: torch.Tensor, freqs: int) -> torch.Tensor:
    """(..., C) -> (..., C * (1 + 2 freqs)): [x, sin(2^k x) for k, c..., cos(2^k x) ...], laid out
    as EgoAllo does: x, then sin of the (channel, k) grid flattened channel-major, then cos of it
    (cos computed as sin(. + pi/2))."""
    *lead, c = x.shape
    coeffs = 2.0 ** torch.arange(freqs, device=x.device, dtype=x.dtype)
    scaled = (x[..., None] * coeffs).reshape(*lead, c * freqs)
    return torch.cat([x, torch.sin(torch.cat([scaled, scaled + math.pi / 2.0], dim=-1))], dim=-1)
