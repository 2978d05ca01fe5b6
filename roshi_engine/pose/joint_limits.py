"""Anatomical joint limits on the SMPL 22-joint topology, as swing-twist angle boxes.

Each local joint rotation `R_local[j]` (joint j relative to its parent, SMPL convention: rest =
T-pose = identity, canonical axes x left, y up, z forward) is split into a twist about the bone's
long axis (the axis of `topology.TPOSE_BONE_DIRECTIONS[j]`: y for the spine, neck, head and legs,
x for the collars and arms, z for the ankles and feet) and a swing about the two other axes,
`q = q_swing ⊗ q_twist`. The three "limit components" (radians, `(..., 3)` in x, y, z order) are
- on the long axis a: the twist angle `2 atan2(q_a, q_w)`;
- on each other axis i: `2 atan2(qs_i, qs_w)` of the swing quaternion `qs` (exactly the swing
  angle for a swing about one axis; smooth everywhere).
A joint stays inside its limits when every component lies in [lo, hi] (`JOINT_LIMITS_DEG`).

Sign conventions (right-hand rule about the canonical axes; same as `roshi_engine.link.motion`):
hip flexion (thigh forward) is -x, knee flexion (shin backward) is +x, spine/neck flexion
(leaning forward) is +x, ankle plantar flexion (toes down) is +x, left elbow flexion is -y (right
+y), left shoulder raise is +z (arms down is about -90° z), left hip abduction is +z. Right-side
limits are the mirror images of the left ones (a mirror across the body's yz plane keeps x
components and negates y and z).

The ranges are generous, soft bounds, meant to forbid impossible poses (knee or elbow
hyperextension, a head turned backwards), not to model a particular subject: published active
ranges of motion widened until each holds 98 % or more of the frames of the Bandai Namco mocap
takes mapped to SMPL (`evaluation.skeleton_map`), whose arm twists are not SMPL's (so elbows and
knees are hinge-like with wide off-axis ranges, and only the hyperextension bounds are tight).
Joint 0 (pelvis) is free.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import torch

from roshi_engine.body.topology import JOINT_NAMES, MIRROR, NUM_JOINTS, TPOSE_BONE_DIRECTIONS
from roshi_engine.geometry.so3 import matrix_to_quat

__all__ = [
    "JOINT_LIMITS_DEG",
    "LONG_AXIS",
    "limit_bounds_rad",
    "limit_components",
    "limit_components_torch",
    "limit_violation_rad",
    "limit_penalty_torch",
    "LimitPenalty",
]

# Left side and centre line: joint name -> (lo (x, y, z), hi (x, y, z)) in degrees.
_LEFT_LIMITS_DEG: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # long axis y (twist); x flexion(-)/extension(+); z abduction(+)/adduction(-)
    "left_hip": ((-130.0, -50.0, -40.0), (40.0, 50.0, 70.0)),
    # hinge-like: flexion +x only (no hyperextension); twist and varus/valgus bounded
    "left_knee": ((0.0, -40.0, -40.0), (160.0, 40.0, 40.0)),
    # long axis z (twist = inversion/eversion); x plantar(+)/dorsi(-) flexion; y toe out/in
    "left_ankle": ((-60.0, -70.0, -60.0), (80.0, 70.0, 60.0)),
    "left_foot": ((-50.0, -15.0, -15.0), (50.0, 15.0, 15.0)),
    # spine, neck and head: long axis y; x flexion(+)/extension(-); z lateral bend
    "spine1": ((-30.0, -30.0, -30.0), (50.0, 30.0, 30.0)),
    "spine2": ((-25.0, -30.0, -25.0), (40.0, 30.0, 25.0)),
    "spine3": ((-25.0, -30.0, -25.0), (40.0, 30.0, 25.0)),
    "neck": ((-50.0, -70.0, -45.0), (60.0, 70.0, 45.0)),
    "head": ((-40.0, -50.0, -35.0), (45.0, 50.0, 35.0)),
    # collar: long axis x; y protraction/retraction; z elevation(+)/depression(-)
    "left_collar": ((-25.0, -45.0, -25.0), (25.0, 45.0, 40.0)),
    # shoulder: long axis x (twist); y horizontal flexion (arm forward is -y); z raise(+)/lower(-)
    "left_shoulder": ((-130.0, -150.0, -120.0), (130.0, 80.0, 120.0)),
    # elbow: flexion about y (left: -y; at most 5° of hyperextension), pronation/supination as
    # twist about x; the off-axis swing (z) is left almost free: mocap rigs mapped to SMPL keep
    # part of the humerus rotation in the forearm, which tilts the elbow's plane far from SMPL's
    "left_elbow": ((-120.0, -160.0, -150.0), (120.0, 5.0, 150.0)),
    # wrist: long axis x; z flexion (palm-down hand down is -z)/extension; y radial/ulnar deviation
    "left_wrist": ((-60.0, -55.0, -90.0), (60.0, 55.0, 90.0)),
}


def _mirror(lo: tuple[float, ...], hi: tuple[float, ...]
            ) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return (lo[0], -hi[1], -hi[2]), (hi[0], -lo[1], -lo[2])


def _build_table() -> np.ndarray:
    table = np.zeros((NUM_JOINTS, 2, 3))
    table[0, 0], table[0, 1] = -180.0, 180.0  # the pelvis is free
    for j in range(1, NUM_JOINTS):
        name = JOINT_NAMES[j]
        if name in _LEFT_LIMITS_DEG:
            lo, hi = _LEFT_LIMITS_DEG[name]
        else:
            lo, hi = _mirror(*_LEFT_LIMITS_DEG[JOINT_NAMES[MIRROR[j]]])
        table[j, 0], table[j, 1] = lo, hi
    table.setflags(write=False)
    return table


JOINT_LIMITS_DEG: np.ndarray = _build_table()
"""(22, 2, 3) degrees: [j, 0] = lower, [j, 1] = upper bound of joint j's limit components
(x, y, z; the long-axis entry is the twist). Row 0 (pelvis) is unbounded. Read-only."""

LONG_AXIS: np.ndarray = np.argmax(np.abs(TPOSE_BONE_DIRECTIONS), axis=-1)
"""(22,) int: index (0 = x, 1 = y, 2 = z) of each joint's long (twist) axis."""
LONG_AXIS.setflags(write=False)


def limit_bounds_rad() -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi), each (21, 3) radians, for joints 1..21 (index k = joint k + 1)."""
    r = np.deg2rad(JOINT_LIMITS_DEG[1:])
    return r[:, 0].copy(), r[:, 1].copy()


def _components_from_quat_np(q: np.ndarray) -> np.ndarray:
    """q (..., 21, 4) wxyz with w >= 0 -> (..., 21, 3) limit components."""
    axis = LONG_AXIS[1:]
    w = q[..., 0]
    v = q[..., 1:]
    onehot = np.eye(3)[axis]                      # (21, 3)
    u = np.sum(v * onehot, axis=-1)               # twist part
    n = np.sqrt(w * w + u * u)
    v_perp = v - u[..., None] * onehot
    cross = np.cross(v, onehot)
    v_s = (w[..., None] * v_perp - u[..., None] * cross) / np.maximum(n, 1e-12)[..., None]
    comp = 2.0 * np.arctan2(v_s, n[..., None])
    twist = 2.0 * np.arctan2(u, w)
    return np.where(onehot > 0, twist[..., None], comp)


def limit_components(R_local: npt.ArrayLike) -> np.ndarray:
    """(..., 21, 3) radians: the limit components of local rotations (..., 21, 3, 3) (numpy)."""
    R = np.asarray(R_local, dtype=np.float64)
    if R.shape[-3:] != (NUM_JOINTS - 1, 3, 3):
        raise ValueError(f"R_local must be (..., 21, 3, 3), got {R.shape}")
    q = matrix_to_quat(R)
    q = np.where(q[..., :1] < 0, -q, q)
    return _components_from_quat_np(q)


def limit_violation_rad(R_local: npt.ArrayLike) -> np.ndarray:
    """(..., 21, 3) radians by which each limit component lies outside its bounds (0 inside)."""
    c = limit_components(R_local)
    lo, hi = limit_bounds_rad()
    return np.maximum(lo - c, 0.0) + np.maximum(c - hi, 0.0)


def _rotvec_to_quat_torch(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors -> (..., 4) wxyz, w = cos(theta/2) (>= 0 for theta <= pi)."""
    theta2 = (v * v).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2.clamp_min(1e-24))
    small = theta2 < 1e-8
    w = torch.where(small, 1.0 - theta2 / 8.0, torch.cos(0.5 * theta))
    s = torch.where(small, 0.5 - theta2 / 48.0, torch.sin(0.5 * theta) / theta)
    return torch.cat([w, s * v], dim=-1)


def limit_components_torch(rotvec_local: torch.Tensor) -> torch.Tensor:
    """(..., 21, 3) limit components (radians) of local rotations given as rotation vectors
    (..., 21, 3) (angle < pi); differentiable, keeps dtype/device."""
    q = _rotvec_to_quat_torch(rotvec_local)
    onehot = torch.as_tensor(np.eye(3)[LONG_AXIS[1:]], dtype=q.dtype, device=q.device)
    w = q[..., :1]
    v = q[..., 1:]
    u = (v * onehot).sum(-1, keepdim=True)
    n = torch.sqrt(w * w + u * u).clamp_min(1e-12)
    v_perp = v - u * onehot
    cross = torch.cross(v, onehot.expand_as(v), dim=-1)
    v_s = (w * v_perp - u * cross) / n
    comp = 2.0 * torch.atan2(v_s, n)
    twist = 2.0 * torch.atan2(u, w)
    return torch.where(onehot > 0, twist, comp)


def limit_penalty_torch(rotvec_local: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor
                        ) -> torch.Tensor:
    """(..., 21, 3) squared violations (rad^2) of the limit components outside [lo, hi] (21, 3)."""
    c = limit_components_torch(rotvec_local)
    return torch.relu(lo - c) ** 2 + torch.relu(c - hi) ** 2



class LimitPenalty:
    """Soft limits of a subset of joints in the form an optimiser wants (torch, fast).

    Works on unit quaternions (w >= 0) of the local rotations and compares
    `2 tan(component / 2)` with `2 tan(bound / 2)` (atan is monotonic, so the same poses are
    inside; no atan is evaluated): the twist ratio `2 q_a / q_w` and the swing ratios
    `2 qs_i / qs_w`. Values are squared violations in those units (~rad^2 for small ones).
    """

    def __init__(self, joints: Sequence[int], *, device: torch.device | str = "cpu",
                 dtype: torch.dtype = torch.float32) -> None:
        j = np.asarray(list(joints), dtype=np.int64)
        if j.size == 0 or j.min() < 1 or j.max() >= NUM_JOINTS:
            raise ValueError(f"joints must be SMPL joints 1..21, got {list(joints)}")
        kw = {"device": device, "dtype": dtype}
        onehot = np.eye(3)[LONG_AXIS[j]]
        # cross(v, e) = M v with M = -hat(e)
        M = np.zeros((j.size, 3, 3))
        for k, e in enumerate(onehot):
            M[k] = -np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
        b = np.deg2rad(JOINT_LIMITS_DEG[j])
        self.onehot = torch.as_tensor(onehot, **kw)
        self.is_long = self.onehot > 0
        self.M = torch.as_tensor(M, **kw)
        self.lo = torch.as_tensor(2.0 * np.tan(0.5 * b[:, 0]), **kw)
        self.hi = torch.as_tensor(2.0 * np.tan(0.5 * b[:, 1]), **kw)

    def ratios(self, w: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        """(..., J, 3) `2 tan(component / 2)` from quaternion parts w (..., J, 1) and
        xyz (..., J, 3)."""
        u = (xyz * self.onehot).sum(-1, keepdim=True)
        n2 = w * w + u * u
        cross = (xyz.unsqueeze(-2) * self.M).sum(-1)
        swing = (w * xyz - u * cross) / n2
        return 2.0 * torch.where(self.is_long, u / w, swing)

    def __call__(self, w: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
        r = self.ratios(w, xyz)
        return torch.relu(self.lo - r) ** 2 + torch.relu(r - self.hi) ** 2
