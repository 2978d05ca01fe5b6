"""Body skeletons on the SMPL 22-joint topology: the default parametric skeleton and refinements.

A `Skeleton` is the rest pose (T-pose, every joint frame = the canonical body frame: x left, y up,
z forward) given as per-joint offsets from the parent joint, in metres, plus the central pupil
frame (CPF) in the head joint's frame (`T_head_cpf`, wxyz + xyz). Forward kinematics lives in
`roshi_engine.body.fk`.

The default skeleton (`default_skeleton(height_m)`) is a symmetrised SMPL-like neutral template
(joint centres of an average adult, about 1.70 m tall; left/right averaged) scaled uniformly by
`height_m / 1.70`: the anthropometric segment proportions of an average body (thigh 0.23 H, shank
0.24 H, upper arm 0.15 H, forearm 0.16 H, hip width 0.07 H, shoulder width 0.23 H, ...). The
CPF (eye midpoint, oriented like the head joint) sits 2.5 cm above and 8 cm in front of the head
joint for a 1.70 m body. When a body estimator's 3D joints are available,
`skeleton_from_joints` keeps the template's bone directions and takes each bone's length from the
median measured length.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from roshi_engine.body.topology import MIRROR, NUM_JOINTS, PARENTS

__all__ = [
    "TEMPLATE_HEIGHT_M",
    "ANKLE_HEIGHT_FRACTION",
    "Skeleton",
    "default_skeleton",
    "skeleton_from_joints",
    "skeleton_from_posed_joints",
    "rest_joints",
    "pelvis_height_m",
    "NUM_BETAS",
]

NUM_BETAS = 16
TEMPLATE_HEIGHT_M = 1.70
"""Standing height (floor to top of the head) of the template, metres."""
ANKLE_HEIGHT_FRACTION = 0.047
"""Ankle joint centre above the sole, as a fraction of the height (8 cm at 1.70 m)."""

# Rest-pose joint positions of the template (metres, canonical frame, pelvis at the origin).
_TEMPLATE_JOINTS = np.array([
    [0.0000, 0.0000, 0.0000],    # 0 pelvis
    [0.0596, -0.0945, -0.0110],  # 1 left_hip
    [-0.0596, -0.0945, -0.0110],  # 2 right_hip
    [0.0000, 0.1308, -0.0267],   # 3 spine1
    [0.1022, -0.4778, -0.0120],  # 4 left_knee
    [-0.1022, -0.4778, -0.0120],  # 5 right_knee
    [0.0000, 0.2660, 0.0000],    # 6 spine2
    [0.0895, -0.8870, -0.0530],  # 7 left_ankle
    [-0.0895, -0.8870, -0.0530],  # 8 right_ankle
    [0.0000, 0.3238, -0.0020],   # 9 spine3
    [0.1197, -0.9396, 0.0924],   # 10 left_foot
    [-0.1197, -0.9396, 0.0924],  # 11 right_foot
    [0.0000, 0.5345, -0.0365],   # 12 neck
    [0.0759, 0.4385, -0.0305],   # 13 left_collar
    [-0.0759, 0.4385, -0.0305],  # 14 right_collar
    [0.0000, 0.5985, 0.0218],    # 15 head
    [0.1952, 0.4785, -0.0447],   # 16 left_shoulder
    [-0.1952, 0.4785, -0.0447],  # 17 right_shoulder
    [0.4510, 0.4643, -0.0698],   # 18 left_elbow
    [-0.4510, 0.4643, -0.0698],  # 19 right_elbow
    [0.7220, 0.4723, -0.0746],   # 20 left_wrist
    [-0.7220, 0.4723, -0.0746],  # 21 right_wrist
])
_TEMPLATE_T_HEAD_CPF = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.025, 0.080])


def _offsets_from_joints(joints: np.ndarray) -> np.ndarray:
    off = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        off[j] = joints[j] - joints[PARENTS[j]]
    return off


def _symmetrise(off: np.ndarray) -> np.ndarray:
    """Average each left/right pair (x mirrored)."""
    mirrored = off[list(MIRROR)] * np.array([-1.0, 1.0, 1.0])
    return 0.5 * (off + mirrored)


@dataclass(frozen=True)
class Skeleton:
    """A body's rest pose on the SMPL 22-joint topology (module docstring)."""

    offsets_m: np.ndarray
    """(22, 3) float64: offset of joint j from its parent in the rest pose, canonical body frame
    (x left, y up, z forward), metres; row 0 (the pelvis) is zero."""
    betas: np.ndarray = field(default_factory=lambda: np.zeros(NUM_BETAS))
    """(16,) SMPL-H shape coefficients; zeros unless the skeleton comes from an SMPL-H model."""
    T_head_cpf: np.ndarray = field(default_factory=lambda: _TEMPLATE_T_HEAD_CPF.copy())
    """(7,) the CPF in the head joint's frame: wxyz + xyz (metres)."""
    height_m: float = TEMPLATE_HEIGHT_M
    """Standing height (m) the skeleton stands for."""
    source: str = "default"
    """"default", "smplh", "fitted" or "estimator"."""

    def __post_init__(self) -> None:
        off = np.asarray(self.offsets_m, dtype=np.float64)
        if off.shape != (NUM_JOINTS, 3) or not np.all(np.isfinite(off)):
            raise ValueError(f"offsets_m must be a finite (22, 3) array, got shape {off.shape}")
        betas = np.asarray(self.betas, dtype=np.float64).reshape(-1)
        if betas.size > NUM_BETAS:
            raise ValueError(f"at most {NUM_BETAS} betas, got {betas.size}")
        betas = np.concatenate([betas, np.zeros(NUM_BETAS - betas.size)])
        T = np.asarray(self.T_head_cpf, dtype=np.float64)
        if T.shape != (7,):
            raise ValueError(f"T_head_cpf must be (7,), got {T.shape}")
        off = off.copy()
        off[0] = 0.0
        for name, arr in (("offsets_m", off), ("betas", betas), ("T_head_cpf", T.copy())):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def bone_lengths(self) -> np.ndarray:
        """(21,) metres: |offset| of joints 1..21 (the bone from each joint's parent to it)."""
        return np.linalg.norm(self.offsets_m[1:], axis=-1)

    @property
    def scale(self) -> float:
        """Height relative to the template (1.0 at 1.70 m)."""
        return self.height_m / TEMPLATE_HEIGHT_M

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (`from_dict` inverts it)."""
        return {"offsets_m": self.offsets_m.tolist(), "betas": self.betas.tolist(),
                "T_head_cpf": self.T_head_cpf.tolist(), "height_m": float(self.height_m),
                "source": self.source}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Skeleton:
        return cls(offsets_m=np.asarray(d["offsets_m"], dtype=np.float64),
                   betas=np.asarray(d.get("betas", np.zeros(NUM_BETAS)), dtype=np.float64),
                   T_head_cpf=np.asarray(d.get("T_head_cpf", _TEMPLATE_T_HEAD_CPF), dtype=np.float64),
                   height_m=float(d.get("height_m", TEMPLATE_HEIGHT_M)), source=str(d.get("source", "default")))


_TEMPLATE_OFFSETS = _symmetrise(_offsets_from_joints(_TEMPLATE_JOINTS))


def default_skeleton(height_m: float = 1.75) -> Skeleton:
    """The template scaled to `height_m` (metres, floor to top of head; 0.5-2.6)."""
    h = float(height_m)
    if not 0.5 < h < 2.6:
        raise ValueError(f"height_m={height_m} is not a human height (0.5-2.6 m)")
    s = h / TEMPLATE_HEIGHT_M
    T = _TEMPLATE_T_HEAD_CPF.copy()
    T[4:] *= s
    return Skeleton(offsets_m=_TEMPLATE_OFFSETS * s, T_head_cpf=T, height_m=h, source="default")


def rest_joints(skeleton: Skeleton) -> np.ndarray:
    """(22, 3) rest-pose joint positions in the canonical frame, pelvis at the origin."""
    P = np.zeros((NUM_JOINTS, 3))
    for j in range(1, NUM_JOINTS):
        P[j] = P[PARENTS[j]] + skeleton.offsets_m[j]
    return P


def pelvis_height_m(skeleton: Skeleton) -> float:
    """Height (m) of the pelvis joint above the floor in the rest pose (feet flat): the lower ankle
    joint's depth below the pelvis plus the ankle height above the sole."""
    P = rest_joints(skeleton)
    return float(-min(P[7, 1], P[8, 1]) + ANKLE_HEIGHT_FRACTION * skeleton.height_m)


def skeleton_from_joints(joints_m: npt.ArrayLike, *, height_m: float | None = None,
                         source: str = "estimator") -> Skeleton:
    """A skeleton whose bone lengths are the median measured lengths of `joints_m`.

    joints_m: (N, 22, 3) or (22, 3) joint positions (any frame, metres) in any pose; frames or
    joints with NaN are ignored per bone. Bone directions come from the template; left and right
    lengths are averaged. Bones that cannot be measured keep the template length scaled to the
    body. `height_m`: the subject's height if known (used for the CPF offset and ankle height),
    else estimated from the measured bones (template proportions).
    """
    J = np.asarray(joints_m, dtype=np.float64)
    if J.ndim == 2:
        J = J[None]
    if J.ndim != 3 or J.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints_m must be (N, 22, 3) or (22, 3), got {np.shape(joints_m)}")
    par = np.array(PARENTS[1:])
    lengths = np.linalg.norm(J[:, 1:] - J[:, par], axis=-1)  # (N, 21)
    with np.errstate(all="ignore"):
        med = np.nanmedian(np.where(np.isfinite(lengths), lengths, np.nan), axis=0)
    tmpl = np.linalg.norm(_TEMPLATE_OFFSETS[1:], axis=-1)
    ok = np.isfinite(med) & (med > 1e-4)
    if not ok.any():
        raise ValueError("no bone could be measured from the given joints")
    body_scale = float(np.median(med[ok] / tmpl[ok]))
    med = np.where(ok, med, tmpl * body_scale)
    # symmetrise lengths
    mirror = np.array(MIRROR[1:]) - 1
    med = 0.5 * (med + med[mirror])
    dirs = _TEMPLATE_OFFSETS[1:] / tmpl[:, None]
    off = np.zeros((NUM_JOINTS, 3))
    off[1:] = dirs * med[:, None]
    h = float(height_m) if height_m is not None else TEMPLATE_HEIGHT_M * body_scale
    T = _TEMPLATE_T_HEAD_CPF.copy()
    T[4:] *= h / TEMPLATE_HEIGHT_M
    return Skeleton(offsets_m=off, T_head_cpf=T, height_m=h, source=source)


def skeleton_from_posed_joints(joints_m: npt.ArrayLike, R_world_B: npt.ArrayLike, *,
                               height_m: float | None = None, source: str = "estimator",
                               symmetric: bool = True) -> Skeleton:
    """A skeleton whose offsets reproduce posed joints through forward kinematics.

    joints_m (N, 22, 3) positions and R_world_B (N, 22, 3, 3) global bone rotations (SMPL
    convention) in one frame (world or camera), e.g. a body estimator's output or mocap mapped
    to SMPL. Each offset is the per-component median over frames of
    `R_world_B[parent]^T (p_j - p_parent)`: the bone as its parent's frame carries it, so
    direction AND length come from the data (unlike `skeleton_from_joints`, which keeps the
    template's directions). With exact inputs FK on this skeleton reproduces the joints.
    symmetric: average left/right offsets (x mirrored), as for a body estimator's noisy output.
    Frames with NaN are ignored per bone; bones never measured keep the template scaled to the
    body. `height_m`: the subject's height, else estimated from the bone lengths.
    """
    J = np.asarray(joints_m, dtype=np.float64)
    R = np.asarray(R_world_B, dtype=np.float64)
    if J.ndim == 2:
        J, R = J[None], R[None]
    if J.shape[1:] != (NUM_JOINTS, 3) or R.shape != J.shape[:2] + (3, 3):
        raise ValueError(f"joints_m must be (N, 22, 3) and R_world_B (N, 22, 3, 3), got "
                         f"{np.shape(joints_m)} and {np.shape(R_world_B)}")
    par = np.array(PARENTS[1:])
    d = J[:, 1:] - J[:, par]  # (N, 21, 3)
    local = np.einsum("nkji,nkj->nki", R[:, par], d)  # R_parent^T d
    with np.errstate(all="ignore"):
        med = np.nanmedian(np.where(np.isfinite(local), local, np.nan), axis=0)  # (21, 3)
    tmpl = np.linalg.norm(_TEMPLATE_OFFSETS[1:], axis=-1)
    ok = np.all(np.isfinite(med), axis=-1) & (np.linalg.norm(np.nan_to_num(med), axis=-1) > 1e-4)
    if not ok.any():
        raise ValueError("no bone could be measured from the given joints")
    lengths = np.linalg.norm(np.nan_to_num(med), axis=-1)
    body_scale = float(np.median(lengths[ok] / tmpl[ok]))
    off = np.zeros((NUM_JOINTS, 3))
    off[1:] = np.where(ok[:, None], np.nan_to_num(med), _TEMPLATE_OFFSETS[1:] * body_scale)
    if symmetric:
        off = _symmetrise(off)
    h = float(height_m) if height_m is not None else TEMPLATE_HEIGHT_M * body_scale
    T = _TEMPLATE_T_HEAD_CPF.copy()
    T[4:] *= h / TEMPLATE_HEIGHT_M
    return Skeleton(offsets_m=off, T_head_cpf=T, height_m=h, source=source)
