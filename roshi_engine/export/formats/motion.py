"""The body motion every exporter writes: plain arrays, from a `PoseResult` or built directly.

`BodyMotion` holds one take's body on the SMPL 22-joint topology (`roshi_engine.body.topology`)
in the SLAM world (Z up, metres, UTC nanoseconds), the fields of `pose.result.PoseResult`:

- `t_ns` (T,) int64 UTC; `valid` (T,) bool (a frame the method did not solve is False and may
  hold NaN);
- `body_quats` (T, 21, 4) wxyz local rotations of joints 1..21 (SMPL convention: identity = the
  T-pose, `R_world_B[j] = R_world_B[parent(j)] @ R_local[j]`);
- `T_world_root` (T, 7) [qw, qx, qy, qz, tx, ty, tz]: the pelvis joint's pose in the world;
- `joints_world` (T, 22, 3) metres; `contacts` (T, 21) probabilities of joints 1..21;
- `offsets_m` (22, 3) rest-pose offsets from the parent (canonical body frame x left, y up,
  z forward), `betas` (16,) SMPL-H shape.

Exporters work on these arrays only (`resample_motion`, `filled_motion` prepare them); the
session side (`load_session_motion`) goes through `roshi_engine.pose.result.load_pose_result`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.body.topology import NUM_JOINTS, PARENTS
from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import quat_multiply, quat_normalize, quat_slerp

__all__ = [
    "BodyMotion",
    "motion_from_pose_result",
    "load_session_motion",
    "global_quats",
    "resample_motion",
    "filled_motion",
    "frame_rate_hz",
]

NUM_BODY = NUM_JOINTS - 1
"""Joints with a local rotation (1..21)."""


@dataclass(frozen=True, eq=False)
class BodyMotion:
    """A take's body motion as plain arrays (module docstring for frames and units)."""

    t_ns: np.ndarray
    """(T,) int64 UTC nanoseconds, increasing."""
    body_quats: np.ndarray
    """(T, 21, 4) float64 wxyz local rotations of joints 1..21."""
    T_world_root: np.ndarray
    """(T, 7) float64 pelvis joint pose in the world [qw, qx, qy, qz, tx, ty, tz]."""
    joints_world: np.ndarray
    """(T, 22, 3) float64 metres, world."""
    offsets_m: np.ndarray
    """(22, 3) float64 rest-pose offset of each joint from its parent (canonical body frame)."""
    betas: np.ndarray = field(default_factory=lambda: np.zeros(16))
    """(16,) SMPL-H shape coefficients (zeros for the default skeleton)."""
    contacts: np.ndarray | None = None
    """(T, 21) float32 contact probabilities of joints 1..21, or None."""
    valid: np.ndarray | None = None
    """(T,) bool; None means every frame with finite values."""
    method: str = ""
    """The pose method that produced the motion ("" when unknown)."""
    provenance: dict[str, Any] = field(default_factory=dict)
    """JSON-safe provenance of the pose result (method, params, versions, input digest)."""
    skeleton_source: str = "default"
    """Where the skeleton came from: "default", "smplh", "fitted" or "estimator"."""

    def __post_init__(self) -> None:
        t = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        T = t.shape[0]
        shapes = {"body_quats": (T, NUM_BODY, 4), "T_world_root": (T, 7),
                  "joints_world": (T, NUM_JOINTS, 3)}
        arrays: dict[str, np.ndarray] = {"t_ns": t}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
            arrays[name] = a
        off = np.asarray(self.offsets_m, dtype=np.float64)
        if off.shape != (NUM_JOINTS, 3):
            raise ValueError(f"offsets_m must have shape (22, 3), got {off.shape}")
        arrays["offsets_m"] = off
        betas = np.asarray(self.betas, dtype=np.float64).reshape(-1)
        arrays["betas"] = np.concatenate([betas, np.zeros(max(0, 16 - betas.size))])[:16]
        if self.contacts is not None:
            c = np.asarray(self.contacts, dtype=np.float32)
            if c.shape != (T, NUM_BODY):
                raise ValueError(f"contacts must have shape {(T, NUM_BODY)}, got {c.shape}")
            arrays["contacts"] = c
        finite = (np.isfinite(arrays["body_quats"]).all(axis=(1, 2))
                  & np.isfinite(arrays["T_world_root"]).all(axis=1)
                  & np.isfinite(arrays["joints_world"]).all(axis=(1, 2)))
        v = finite if self.valid is None else (np.asarray(self.valid, dtype=bool).reshape(-1)
                                               & finite)
        if v.shape != (T,):
            raise ValueError(f"valid must have shape ({T},), got {v.shape}")
        arrays["valid"] = v
        for name, a in arrays.items():
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def fps(self) -> float:
        """Frame rate (Hz) from the median frame interval (`frame_rate_hz`)."""
        return frame_rate_hz(self.t_ns)

    def global_quats(self) -> np.ndarray:
        """(T, 22, 4) wxyz bone rotations R_world_B (joint 0 = the root's rotation)."""
        return global_quats(self.T_world_root[:, :4], self.body_quats)


def frame_rate_hz(t_ns: np.ndarray) -> float:
    """Frames per second of a time grid: 1e9 / median interval, rounded to an integer when
    within 0.1 % of one; 30.0 for fewer than two frames."""
    t = np.asarray(t_ns, dtype=np.int64)
    if t.shape[0] < 2:
        return 30.0
    dt = float(np.median(np.diff(t)))
    if dt <= 0:
        raise ValueError("timestamps must increase")
    fps = 1e9 / dt
    return float(round(fps)) if abs(fps - round(fps)) < 1e-3 * fps else fps


def global_quats(q_world_root: np.ndarray, body_quats: np.ndarray) -> np.ndarray:
    """(..., 22, 4) wxyz `R_world_B` from the root rotation (..., 4) and local rotations
    (..., 21, 4), composed down the SMPL tree."""
    out = [np.asarray(q_world_root, dtype=np.float64)]
    for j in range(1, NUM_JOINTS):
        out.append(quat_multiply(out[PARENTS[j]], body_quats[..., j - 1, :]))
    return np.stack(out, axis=-2)


def motion_from_pose_result(result: Any) -> BodyMotion:
    """A `BodyMotion` from a `roshi_engine.pose.result.PoseResult` (attribute access only)."""
    sk = result.skeleton
    return BodyMotion(
        t_ns=result.t_ns, body_quats=result.body_quats, T_world_root=result.T_world_root,
        joints_world=result.joints_world, offsets_m=sk.offsets_m, betas=sk.betas,
        contacts=getattr(result, "contacts", None), valid=getattr(result, "valid", None),
        method=str(getattr(result, "method", "")),
        provenance=dict(getattr(result, "provenance", {}) or {}),
        skeleton_source=str(getattr(sk, "source", "default")))


def load_session_motion(session_dir: str | Path, method: str | None = None) -> BodyMotion:
    """The session's pose result (`method`, or the most recent when None) as a `BodyMotion`.

    Raises `InputFileError` when the session has no pose result yet (run `roshi process`)."""
    try:
        from roshi_engine.pose.result import load_pose_result
    except ImportError as e:  # the pose stage is not installed in this build
        raise InputFileError(f"cannot read pose results ({e})", path=session_dir,
                             hint="run `roshi process` first") from None
    return motion_from_pose_result(load_pose_result(session_dir, method))


def resample_motion(motion: BodyMotion, fps: float | None) -> BodyMotion:
    """`motion` on a regular grid of `fps` Hz from its first frame (None, or within 0.1 % of the
    native rate: unchanged). Rotations are slerped, positions and contacts interpolated linearly;
    a new frame is valid only when the source frames it draws on are valid (a grid time on a
    source frame takes that frame alone)."""
    if fps is None or len(motion) < 2:
        return motion
    fps = float(fps)
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    if abs(fps - motion.fps) < 1e-3 * fps:
        return motion
    t = motion.t_ns
    step = 1e9 / fps
    n = int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1
    t_new = t[0] + np.round(np.arange(n) * step).astype(np.int64)
    i1 = np.clip(np.searchsorted(t, t_new, side="right"), 1, len(t) - 1)
    i0 = i1 - 1
    w = ((t_new - t[i0]) / np.maximum(t[i1] - t[i0], 1)).clip(0.0, 1.0)

    def exact(mixed: np.ndarray, a: np.ndarray) -> np.ndarray:
        """A grid time on a source frame takes that frame (its neighbour may be NaN)."""
        ww = w.reshape((-1,) + (1,) * (a.ndim - 1))
        return np.where(ww == 0.0, a[i0], np.where(ww == 1.0, a[i1], mixed))

    def lerp(a: np.ndarray) -> np.ndarray:
        ww = w.reshape((-1,) + (1,) * (a.ndim - 1))
        with np.errstate(invalid="ignore"):
            return exact((1.0 - ww) * a[i0] + ww * a[i1], a)

    def slerp(q: np.ndarray) -> np.ndarray:
        ww = w.reshape((-1,) + (1,) * (q.ndim - 2))
        with np.errstate(invalid="ignore"):
            mixed = quat_normalize(quat_slerp(q[i0], q[i1],
                                              np.broadcast_to(ww, q[i0].shape[:-1])))
        return exact(mixed, q)

    root = np.concatenate([slerp(motion.T_world_root[:, :4]), lerp(motion.T_world_root[:, 4:])],
                          axis=-1)
    valid = (motion.valid[i0] | (w == 1.0)) & (motion.valid[i1] | (w == 0.0))
    contacts = None if motion.contacts is None else lerp(motion.contacts.astype(np.float64))
    return replace(motion, t_ns=t_new, body_quats=slerp(motion.body_quats), T_world_root=root,
                   joints_world=lerp(motion.joints_world), contacts=contacts, valid=valid)


def filled_motion(motion: BodyMotion) -> BodyMotion:
    """`motion` with every invalid frame replaced by the nearest earlier valid frame (the first
    valid frame before it), for formats that cannot say "missing" (BVH, AMASS). `valid` is kept.
    A motion with no valid frame is an `InputFileError`."""
    v = motion.valid
    if not v.any():
        raise InputFileError("the pose result has no valid frame to export", field="valid")
    if v.all():
        return motion
    idx = np.where(v, np.arange(len(v)), -1)
    idx = np.maximum.accumulate(idx)
    idx[idx < 0] = int(np.argmax(v))
    contacts = None if motion.contacts is None else motion.contacts[idx]
    return replace(motion, body_quats=motion.body_quats[idx], T_world_root=motion.T_world_root[idx],
                   joints_world=motion.joints_world[idx], contacts=contacts, valid=v.copy())
