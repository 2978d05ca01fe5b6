"""Forward kinematics on the SMPL 22-joint topology (torch, batched, differentiable; numpy wrappers).

Conventions (topology module): `R_world_B[j] = R_world_B[parent(j)] @ R_local[j]`, joint positions
`p[j] = p[parent(j)] + R_world_B[parent(j)] @ offsets_m[j]` (the parent's frame carries the bone to
j; the rest pose has every frame = identity). `R_local` holds joints 1..21 (index k = joint k+1);
the root (pelvis, joint 0) pose is `R_world_root`, `t_world_root` (the pelvis joint's position).

Shapes: rotations (..., 3, 3), positions (..., 3), offsets (22, 3) metres, 7-vector poses
[qw, qx, qy, qz, tx, ty, tz]. The CPF (central pupil frame) is `T_head_cpf` composed onto the
head joint (15).
"""

from __future__ import annotations

from typing import Any

from typing import TYPE_CHECKING

import numpy as np

from roshi_engine.body.topology import HEAD, NUM_JOINTS, PARENTS
from roshi_engine.geometry.so3 import matrix_to_quat, quat_to_matrix

if TYPE_CHECKING:  # torch is imported lazily: the numpy functions (and CLI start-up) do not need it
    import torch

__all__ = [
    "local_to_global",
    "global_to_local",
    "forward_kinematics",
    "fk_numpy",
    "cpf_pose",
    "cpf_pose_torch",
    "root_from_cpf",
    "root_from_cpf_torch",
]

_HEAD_CHAIN: tuple[int, ...] = (3, 6, 9, 12, 15)  # spine1, spine2, spine3, neck, head


def _is_torch(x: Any) -> bool:
    return type(x).__module__.startswith("torch")


def _mm(a: Any, b: Any) -> Any:
    return a @ b


def _T(a: Any) -> Any:
    return a.transpose(-1, -2) if _is_torch(a) else np.swapaxes(a, -1, -2)


def local_to_global(R_world_root: Any, R_local: Any) -> Any:
    """(..., 3, 3) root + (..., 21, 3, 3) local -> (..., 22, 3, 3) global bone rotations R_world_B.
    Works on torch tensors or numpy arrays (same type out)."""
    import torch

    from roshi_engine.geometry import torch_so3  # noqa: F401
    out = [R_world_root]
    for j in range(1, NUM_JOINTS):
        out.append(_mm(out[PARENTS[j]], R_local[..., j - 1, :, :]))
    if _is_torch(R_local):
        return torch.stack(out, dim=-3)
    return np.stack(out, axis=-3)


def global_to_local(R_world_B: Any) -> tuple[Any, Any]:
    """(..., 22, 3, 3) global -> (R_world_root (..., 3, 3), R_local (..., 21, 3, 3)), torch or numpy."""
    par = list(PARENTS[1:])
    R_par = R_world_B[..., par, :, :]
    R_loc = _T(R_par) @ R_world_B[..., 1:, :, :]
    return R_world_B[..., 0, :, :], R_loc


def forward_kinematics(R_world_root: torch.Tensor, t_world_root: torch.Tensor, R_local: torch.Tensor,
                       offsets_m: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """Joint positions (..., 22, 3) and global rotations (..., 22, 3, 3) from the root pose and the
    local rotations (torch; differentiable in every input)."""
    import torch

    from roshi_engine.geometry import torch_so3  # noqa: F401
    off = torch.as_tensor(np.array(offsets_m) if not _is_torch(offsets_m) else offsets_m,
                          dtype=R_local.dtype, device=R_local.device)
    R = [R_world_root]
    p = [t_world_root]
    for j in range(1, NUM_JOINTS):
        pj = PARENTS[j]
        R.append(R[pj] @ R_local[..., j - 1, :, :])
        p.append(p[pj] + (R[pj] @ off[j].unsqueeze(-1)).squeeze(-1))
    return torch.stack(p, dim=-2), torch.stack(R, dim=-3)


def fk_numpy(R_world_root: np.ndarray, t_world_root: np.ndarray, R_local: np.ndarray,
             offsets_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`forward_kinematics` on numpy arrays (float64)."""
    R_world_root = np.asarray(R_world_root, dtype=np.float64)
    t_world_root = np.asarray(t_world_root, dtype=np.float64)
    R_local = np.asarray(R_local, dtype=np.float64)
    off = np.asarray(offsets_m, dtype=np.float64)
    R = [R_world_root]
    p = [t_world_root]
    for j in range(1, NUM_JOINTS):
        pj = PARENTS[j]
        R.append(R[pj] @ R_local[..., j - 1, :, :])
        p.append(p[pj] + np.einsum("...ij,j->...i", R[pj], off[j]))
    return np.stack(p, axis=-2), np.stack(R, axis=-3)


def cpf_pose(R_world_B: np.ndarray, joints: np.ndarray, T_head_cpf: np.ndarray) -> np.ndarray:
    """(..., 7) T_world_cpf from global rotations (..., 22, 3, 3) and joints (..., 22, 3) (numpy)."""
    T_head_cpf = np.array(T_head_cpf, dtype=np.float64)
    R_head = np.asarray(R_world_B, dtype=np.float64)[..., HEAD, :, :]
    R_cpf = R_head @ quat_to_matrix(T_head_cpf[:4])
    p_cpf = np.asarray(joints, dtype=np.float64)[..., HEAD, :] + np.einsum("...ij,j->...i", R_head, T_head_cpf[4:])
    return np.concatenate([matrix_to_quat(R_cpf), p_cpf], axis=-1)


def cpf_pose_torch(R_world_B: torch.Tensor, joints: torch.Tensor, T_head_cpf: Any
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """(R_world_cpf (..., 3, 3), p_world_cpf (..., 3)) in torch."""
    import torch

    from roshi_engine.geometry import torch_so3  # noqa: F401
    T = torch.as_tensor(np.array(T_head_cpf, dtype=np.float64), dtype=R_world_B.dtype, device=R_world_B.device)
    R_head = R_world_B[..., HEAD, :, :]
    R_cpf = R_head @ torch_so3.quat_to_matrix(T[:4])
    p_cpf = joints[..., HEAD, :] + (R_head @ T[4:].unsqueeze(-1)).squeeze(-1)
    return R_cpf, p_cpf


def _root_cpf_torch(R_local: torch.Tensor, offsets_m: Any, T_head_cpf: Any
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """CPF pose in the pelvis (root) frame from the spine/neck/head chain only."""
    import torch

    from roshi_engine.geometry import torch_so3  # noqa: F401
    off = torch.as_tensor(np.array(offsets_m) if not _is_torch(offsets_m) else offsets_m,
                          dtype=R_local.dtype, device=R_local.device)
    shape = R_local.shape[:-3]
    R = torch.eye(3, dtype=R_local.dtype, device=R_local.device).expand(shape + (3, 3))
    p = torch.zeros(shape + (3,), dtype=R_local.dtype, device=R_local.device)
    for j in _HEAD_CHAIN:
        p = p + (R @ off[j].unsqueeze(-1)).squeeze(-1)
        R = R @ R_local[..., j - 1, :, :]
    T = torch.as_tensor(np.array(T_head_cpf, dtype=np.float64), dtype=R_local.dtype, device=R_local.device)
    p = p + (R @ T[4:].unsqueeze(-1)).squeeze(-1)
    R = R @ torch_so3.quat_to_matrix(T[:4])
    return R, p


def root_from_cpf_torch(R_world_cpf: torch.Tensor, p_world_cpf: torch.Tensor, R_local: torch.Tensor,
                        offsets_m: Any, T_head_cpf: Any) -> tuple[torch.Tensor, torch.Tensor]:
    """(R_world_root, t_world_root) such that FK with `R_local` puts the CPF at the given pose
    (torch; differentiable). Only the spine1..head local rotations matter."""
    R_root_cpf, p_root_cpf = _root_cpf_torch(R_local, offsets_m, T_head_cpf)
    R_world_root = R_world_cpf @ R_root_cpf.transpose(-1, -2)
    t_world_root = p_world_cpf - (R_world_root @ p_root_cpf.unsqueeze(-1)).squeeze(-1)
    return R_world_root, t_world_root


def root_from_cpf(T_world_cpf: np.ndarray, R_local: np.ndarray, skeleton: Any) -> np.ndarray:
    """(..., 7) T_world_root from (..., 7) T_world_cpf and (..., 21, 3, 3) local rotations (numpy),
    for a `Skeleton` (its offsets and T_head_cpf)."""
    import torch

    from roshi_engine.geometry import torch_so3  # noqa: F401
    T = np.asarray(T_world_cpf, dtype=np.float64)
    R_w = torch.as_tensor(quat_to_matrix(T[..., :4]))
    p_w = torch.as_tensor(T[..., 4:])
    R_l = torch.as_tensor(np.asarray(R_local, dtype=np.float64))
    R_root, t_root = root_from_cpf_torch(R_w, p_w, R_l, skeleton.offsets_m, skeleton.T_head_cpf)
    return np.concatenate([matrix_to_quat(R_root.numpy()), t_root.numpy()], axis=-1)
