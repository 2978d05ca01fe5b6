"""SO(3) helpers in torch (batched, differentiable): the torch twins of `geometry.so3`.

Shapes: quaternions (..., 4) wxyz; rotation matrices (..., 3, 3); rotation vectors (..., 3)
(axis * angle, radians); 6D rotations (..., 6) = the first two columns of the matrix (Zhou et al.).
Every function keeps the input's dtype and device.
"""

from __future__ import annotations

import torch

__all__ = [
    "quat_to_matrix",
    "matrix_to_quat",
    "so3_exp",
    "so3_log",
    "project_to_so3",
    "rot6d_to_matrix",
    "matrix_to_rot6d",
    "geodesic_angle",
    "yaw_matrix",
]


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """(..., 4) wxyz (normalised here) -> (..., 3, 3)."""
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    w, x, y, z = q.unbind(-1)
    m = torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 4) wxyz with w >= 0 (Shepperd's method, branch by the largest term)."""
    m = R.reshape(R.shape[:-2] + (9,))
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.unbind(-1)
    t = torch.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                     1 - m00 + m11 - m22, 1 - m00 - m11 + m22], dim=-1)
    k = t.argmax(dim=-1, keepdim=True)
    s = torch.sqrt(t.clamp_min(1e-12))  # 2*|component|
    cand = torch.stack([
        torch.stack([s[..., 0], (m21 - m12) / s[..., 0], (m02 - m20) / s[..., 0], (m10 - m01) / s[..., 0]], -1),
        torch.stack([(m21 - m12) / s[..., 1], s[..., 1], (m01 + m10) / s[..., 1], (m02 + m20) / s[..., 1]], -1),
        torch.stack([(m02 - m20) / s[..., 2], (m01 + m10) / s[..., 2], s[..., 2], (m12 + m21) / s[..., 2]], -1),
        torch.stack([(m10 - m01) / s[..., 3], (m02 + m20) / s[..., 3], (m12 + m21) / s[..., 3], s[..., 3]], -1),
    ], dim=-2) * 0.5
    q = torch.gather(cand, -2, k.unsqueeze(-1).expand(k.shape[:-1] + (1, 4))).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    return torch.where(q[..., :1] < 0, -q, q)


def _hat(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(v.shape[:-1] + (3, 3))


def so3_exp(rotvec: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 3, 3) (Rodrigues; smooth at zero)."""
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True).unsqueeze(-1)
    theta = torch.sqrt(theta2.clamp_min(1e-24))
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp_min(1e-24))
    K = _hat(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(K.shape)
    return eye + a * K + b * (K @ K)


def so3_log(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) rotation vectors, angle in [0, pi] (via the quaternion: stable)."""
    q = matrix_to_quat(R)
    v = q[..., 1:]
    s = v.norm(dim=-1, keepdim=True)
    angle = 2 * torch.atan2(s, q[..., :1])
    scale = torch.where(s < 1e-8, 2.0 / q[..., :1].clamp_min(1e-12), angle / s.clamp_min(1e-12))
    return v * scale


def project_to_so3(M: torch.Tensor) -> torch.Tensor:
    """Nearest rotation to each (..., 3, 3) matrix (SVD, determinant fixed to +1)."""
    U, _, Vh = torch.linalg.svd(M)
    d = torch.linalg.det(U @ Vh)
    D = torch.ones(M.shape[:-1], dtype=M.dtype, device=M.device)
    D = torch.cat([D[..., :2], d.unsqueeze(-1)], dim=-1)
    return U @ torch.diag_embed(D) @ Vh


def rot6d_to_matrix(x: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3): Gram-Schmidt of the two columns a1 = x[..., :3], a2 = x[..., 3:]."""
    a1, a2 = x[..., :3], x[..., 3:]
    b1 = a1 / a1.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    a2 = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    b2 = a2 / a2.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def matrix_to_rot6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 6): the first two columns."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def geodesic_angle(R1: torch.Tensor, R2: torch.Tensor) -> torch.Tensor:
    """(...) angle (rad) of R1^T R2, computed stably (atan2 of the skew and trace parts)."""
    M = R1.transpose(-1, -2) @ R2
    tr = M[..., 0, 0] + M[..., 1, 1] + M[..., 2, 2]
    skew = torch.stack([M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0],
                        M[..., 1, 0] - M[..., 0, 1]], dim=-1)
    return torch.atan2(skew.norm(dim=-1).clamp_min(1e-12), tr - 1)


def yaw_matrix(angle: torch.Tensor) -> torch.Tensor:
    """(...) angles (rad) -> (..., 3, 3) rotations about world Z."""
    c, s = torch.cos(angle), torch.sin(angle)
    o, i = torch.zeros_like(angle), torch.ones_like(angle)
    return torch.stack([c, -s, o, s, c, o, o, o, i], dim=-1).reshape(angle.shape + (3, 3))
