"""What every pose method starts from: calibrated bone orientations of the nine tracked segments in
the SLAM world, the head (CPF) trajectory and the floor, on the head trajectory's 30 Hz UTC grid.

`load_pose_inputs(session)`:

1. Samples (`session.open_session(...).samples()`), per tracker sorted by time; the applied
   IMU→head clock offset (the manifest's `extra.sync.applied.imu_to_aria_ns`, 0 if none)
   is added to every sample time (the grid is the head's timebase).
2. Calibration per sample: the version in force at the sample's own time
   (`calibration.store.calibration_at`), then the paper's Eq. 1 per sample,
   `R_Wp_B = R_Wp_Wi R_Wi_S R_B_S^T` (as `DriftMonitor.bone_orientations` does). Samples before
   the first version, or of a tracker the version leaves unsolved (null), have no bone
   orientation.
3. Each segment's bone orientations are put on the head grid: a grid time between two samples
   at most `max_gap_s` (100 ms) apart gets their slerp; a grid time equal to a sample time
   takes it; anything else (a longer gap, before the first or after the last sample, no
   calibration) is invalid (`bone_valid` False, NaN).
4. `R_world_Wp` (yaw only; both worlds are gravity-aligned, Z up): over every frame where the
   pelvis bone and the head are valid, the heading (angle about world z) of the CPF forward
   axis (CPF z) minus the heading of the pelvis bone's forward axis (SMPL bone z), both
   projected on the floor plane; frames whose forward axis is within 60° of vertical are left
   out. The estimate is a robust circular mean of these differences: the circular mean, then
   three passes of the circular mean over the differences within 45° of the current estimate.
   It assumes the wearer's head faces, on average over the take, where the pelvis faces
   (looking left and right cancels; a take spent looking sideways biases it by that angle).
   `info["heading"]` records the estimate, the spread (circular std of the inliers) and the
   inlier fraction. `R_world_B = R_world_Wp R_Wp_B`.
5. The grid is cut to the span from the first to the last frame where the head and at least
   one bone are valid.
6. Floor: `floor.json` (`height_m`) beside the head trajectory (imports/aria, ...), else the
   head-height fallback: the head-height quantile minus the upright eye height of the skeleton
   when it is measured (body estimator / SMPL-H), else `aria.floor.floor_from_head` with the
   manifest's subject height (a population eye-height ratio).
7. Skeleton: the one given; else, when the calibration take has a body estimate with 3D joints
   (`imports/roshi_reference/body_estimator.npz`: R_C_B and joints_C), the default skeleton refined
   from it (`estimator_skeleton`: bone offsets measured in the parent bone frames, median over
   the frames, left/right averaged); else `body.skeleton.default_skeleton(subject height or 1.75 m)`.

Bad or missing inputs raise `InputFileError` with one line naming the session and what is
missing (no calibration: run roshi calibrate; no head trajectory: import Aria/MPS data).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.body.skeleton import Skeleton, default_skeleton
from roshi_engine.body.topology import SEGMENT_TO_JOINT
from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import (matrix_to_quat, quat_conjugate, quat_multiply,
                                       quat_normalize, quat_slerp, quat_to_matrix)
from roshi_engine.link.segments import SEGMENTS

__all__ = [
    "SEGMENT_JOINTS",
    "MAX_GAP_S",
    "HEAD_KINDS",
    "find_head_file",
    "imu_offset_ns",
    "PoseInputs",
    "load_pose_inputs",
    "estimate_world_yaw",
    "resample_bone_quats",
    "apply_calibration",
]

SEGMENT_JOINTS: tuple[int, ...] = tuple(SEGMENT_TO_JOINT[s] for s in SEGMENTS)
"""SMPL joint carrying each of the nine `SEGMENTS`, in order (0, 16, 17, 18, 19, 1, 2, 4, 5)."""
MAX_GAP_S = 0.1
"""Samples farther apart than this (s) are not interpolated between."""
HEAD_KINDS: tuple[str, ...] = ("aria", "roshi_reference", "tum")
"""Import folders searched for the head trajectory, in order (as `sync.report.HEAD_KINDS`)."""

_HEADING_MIN_HORIZONTAL = 0.5   # |horizontal part| of the forward axis (cos 60° from vertical)
_HEADING_INLIER_RAD = np.deg2rad(45.0)
_HEADING_MIN_FRAMES = 10


@dataclass(frozen=True, eq=False)
class PoseInputs:
    """A take's inputs to the pose methods, on one UTC grid of T frames (module docstring)."""

    t_ns: np.ndarray
    """(T,) int64 UTC ns: the head trajectory's grid (30 Hz) where IMU data overlaps."""
    R_world_B: np.ndarray
    """(T, 9, 3, 3) float64 bone orientations of `SEGMENTS` in the SLAM world
    (`R_world_Wp R_Wp_Wi R_Wi_S R_B_S^T`); NaN where not `bone_valid`."""
    bone_valid: np.ndarray
    """(T, 9) bool."""
    T_world_cpf: np.ndarray
    """(T, 7) float64 head (CPF) poses [qw, qx, qy, qz, tx, ty, tz], metres; NaN where invalid."""
    head_valid: np.ndarray
    """(T,) bool."""
    floor_z: float
    """Floor height in world z (m)."""
    R_world_Wp: np.ndarray
    """(3, 3) yaw-only rotation: the pelvis IMU's world -> the SLAM world (estimated)."""
    calibration_versions: np.ndarray
    """(T,) int64 calibration version in force at each frame (0 = none)."""
    skeleton: Skeleton
    """The body's rest pose (offsets, betas, T_head_cpf)."""
    session_dir: str
    """The session folder ("" for inputs built in memory)."""
    info: dict[str, Any] = field(default_factory=dict)
    """JSON-ready details: imu_offset_ns, heading estimate, floor source, head source, ..."""

    def __post_init__(self) -> None:
        T = int(np.asarray(self.t_ns).shape[0])
        checks = {"R_world_B": (T, 9, 3, 3), "bone_valid": (T, 9), "T_world_cpf": (T, 7),
                  "head_valid": (T,), "calibration_versions": (T,), "R_world_Wp": (3, 3)}
        for name, shape in checks.items():
            got = np.shape(getattr(self, name))
            if got != shape:
                raise ValueError(f"PoseInputs.{name} must have shape {shape}, not {got}")

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    @property
    def rate_hz(self) -> float:
        """Frame rate of the grid (Hz), from the median spacing (30.0 for < 2 frames)."""
        if len(self) < 2:
            return 30.0
        return float(1e9 / np.median(np.diff(self.t_ns)))

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame plus one frame (s)."""
        return len(self) / self.rate_hz if len(self) else 0.0

    def versions_used(self) -> list[int]:
        """Calibration versions in force somewhere in the take, ascending (0 left out)."""
        return [int(v) for v in np.unique(self.calibration_versions) if v > 0]

    def input_digest(self) -> str:
        """sha256 (hex) over every array and the skeleton: equal digests mean equal inputs."""
        h = hashlib.sha256()
        bv = np.asarray(self.bone_valid, bool)
        hv = np.asarray(self.head_valid, bool)
        R = np.where(bv[..., None, None], np.asarray(self.R_world_B, np.float64), 0.0)
        Tc = np.where(hv[:, None], np.asarray(self.T_world_cpf, np.float64), 0.0)
        for a in (np.asarray(self.t_ns, np.int64), R, bv, Tc, hv,
                  np.asarray(self.R_world_Wp, np.float64),
                  np.asarray(self.calibration_versions, np.int64),
                  np.asarray([self.floor_z], np.float64)):
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a).tobytes())
        h.update(json.dumps(self.skeleton.to_dict(), sort_keys=True).encode())
        return h.hexdigest()


# --------------------------------------------------------------------------------------------
# steps (pure functions, tested on their own)


def apply_calibration(q_Wi_S: np.ndarray, q_B_S: np.ndarray, q_Wp_Wi: np.ndarray) -> np.ndarray:
    """Eq. 1 on wxyz quaternions: `(N, 4)` readings with `(N, 4)` (or (4,)) mounts and IMU-world
    alignments -> `(N, 4)` `q_Wp_B = q_Wp_Wi ⊗ q_Wi_S ⊗ conj(q_B_S)`."""
    q = quat_normalize(np.asarray(q_Wi_S, np.float64))
    return quat_multiply(quat_multiply(np.broadcast_to(q_Wp_Wi, q.shape), q),
                         quat_conjugate(np.broadcast_to(q_B_S, q.shape)))


def resample_bone_quats(t_ns: np.ndarray, q: np.ndarray, grid_ns: np.ndarray, *,
                        max_gap_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Put a rotation stream on a grid by slerp between the bracketing samples.

    t_ns (N,) int64 sorted (repeats allowed); q (N, 4) wxyz, NaN rows = missing; grid_ns (M,).
    A grid time equal to a sample time takes that sample (the last of repeats); one strictly
    between two samples at most `max_gap_ns` apart, both finite, gets their slerp. Returns
    ((M, 4) wxyz, NaN where invalid; (M,) bool valid)."""
    t = np.asarray(t_ns, np.int64)
    g = np.asarray(grid_ns, np.int64)
    q = np.asarray(q, np.float64)
    m = g.shape[0]
    out = np.full((m, 4), np.nan)
    if t.size == 0:
        return out, np.zeros(m, bool)
    finite = np.all(np.isfinite(q), axis=1)
    nxt = np.searchsorted(t, g, side="right")
    prv = nxt - 1
    pi = np.clip(prv, 0, t.size - 1)
    ni = np.clip(nxt, 0, t.size - 1)
    has_prev = prv >= 0
    exact = has_prev & (t[pi] == g) & finite[pi]
    interp = (has_prev & (nxt < t.size) & ~(t[pi] == g) & finite[pi] & finite[ni]
              & (t[ni] - t[pi] <= max_gap_ns))
    out[exact] = q[pi[exact]]
    if interp.any():
        a, b = pi[interp], ni[interp]
        u = (g[interp] - t[a]).astype(np.float64) / (t[b] - t[a]).astype(np.float64)
        out[interp] = quat_slerp(q[a], q[b], u)
    return out, exact | interp


def _wrap(a: np.ndarray) -> np.ndarray:
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _circ_mean(a: np.ndarray) -> float:
    return float(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a))))


def estimate_world_yaw(R_Wp_pelvis: np.ndarray, R_world_cpf: np.ndarray
                       ) -> tuple[float, dict[str, Any]]:
    """Yaw (rad) of `R_world_Wp` from paired pelvis-bone (in Wp) and CPF (in the SLAM world)
    orientations `(N, 3, 3)` (valid frames only): the robust circular mean of
    heading(CPF forward) − heading(pelvis forward) (module docstring, step 4).

    Returns (yaw_rad, info) with info {yaw_deg, spread_deg, inlier_fraction, frames}. Raises
    ValueError with fewer than 10 usable frames."""
    f_p = np.asarray(R_Wp_pelvis, np.float64)[..., :, 2]
    f_c = np.asarray(R_world_cpf, np.float64)[..., :, 2]
    ok = ((np.hypot(f_p[:, 0], f_p[:, 1]) >= _HEADING_MIN_HORIZONTAL)
          & (np.hypot(f_c[:, 0], f_c[:, 1]) >= _HEADING_MIN_HORIZONTAL))
    if int(ok.sum()) < _HEADING_MIN_FRAMES:
        raise ValueError(f"only {int(ok.sum())} frames with a horizontal pelvis and head "
                         f"forward axis (need {_HEADING_MIN_FRAMES})")
    d = _wrap(np.arctan2(f_c[ok, 1], f_c[ok, 0]) - np.arctan2(f_p[ok, 1], f_p[ok, 0]))
    yaw = _circ_mean(d)
    inl = np.ones(d.shape, bool)
    for _ in range(3):
        inl = np.abs(_wrap(d - yaw)) <= _HEADING_INLIER_RAD
        if not inl.any():
            inl = np.ones(d.shape, bool)
            break
        yaw = _circ_mean(d[inl])
    r = _wrap(d[inl] - yaw)
    R_len = float(np.hypot(np.mean(np.cos(r)), np.mean(np.sin(r))))
    spread = float(np.degrees(np.sqrt(max(0.0, -2.0 * np.log(max(R_len, 1e-12))))))
    return yaw, {"yaw_deg": float(np.degrees(yaw)), "spread_deg": spread,
                 "inlier_fraction": float(inl.mean()), "frames": int(d.size)}


def _yaw_matrix(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# the session reader


def _missing(session: Path, what: str, hint: str) -> InputFileError:
    return InputFileError(what, path=session, hint=hint)


def find_head_file(session: Path) -> Path | None:
    """`imports/<kind>/head_trajectory.arrow` for the first of `HEAD_KINDS` that has one (the
    rule of `sync.report.find_head_trajectory`, without importing the sync stage)."""
    for kind in HEAD_KINDS:
        p = session / "imports" / kind / "head_trajectory.arrow"
        if p.exists():
            return p
    return None


def imu_offset_ns(manifest: dict[str, Any]) -> int:
    """The applied IMU→head clock offset (ns): `extra.sync.applied.imu_to_aria_ns`, 0 if none
    (what `sync.report.applied_offsets` reads)."""
    sync = (manifest.get("extra") or {}).get("sync")
    applied = sync.get("applied") if isinstance(sync, dict) else None
    v = applied.get("imu_to_aria_ns") if isinstance(applied, dict) else None
    return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else 0


def _head(session: Path, rate_hz: float):
    from roshi_engine.aria.head import (HeadResampleConfig, read_head_trajectory,
                                        resample_poses)
    path = find_head_file(session)
    if path is None:
        raise _missing(session, "has no head trajectory (imports/aria, imports/roshi_reference "
                       "or imports/tum head_trajectory.arrow)",
                       f"import Aria/MPS data first: roshi import aria MPS_DIR [VRS] "
                       f"--session {session}")
    head = read_head_trajectory(path)
    if not np.isclose(head.rate_hz, rate_hz, rtol=1e-6):
        ok = head.valid & np.all(np.isfinite(head.Ts_world_cpf), axis=1)
        if int(ok.sum()) < 2:
            raise InputFileError("has fewer than 2 valid head poses", path=path)
        head = resample_poses(head.t_utc_ns[ok], head.Ts_world_cpf[ok], head.quality[ok],
                              config=HeadResampleConfig(rate_hz=rate_hz,
                                                        max_gap_s=max(head.max_gap_s, 0.05)
                                                        if np.isfinite(head.max_gap_s)
                                                        else 0.05),
                              source=head.source)
    return path, head


def _skeleton_eye_height_m(sk: Skeleton) -> float:
    """CPF height above the floor when the skeleton stands upright (rest pose, feet flat)."""
    from roshi_engine.body.skeleton import pelvis_height_m, rest_joints
    from roshi_engine.body.topology import HEAD
    return float(pelvis_height_m(sk) + rest_joints(sk)[HEAD, 1] + sk.T_head_cpf[5])


def _floor(session: Path, head_path: Path, head_z: np.ndarray,
           subject_height_m: float | None, skeleton: Skeleton | None = None
           ) -> tuple[float, dict[str, Any]]:
    from roshi_engine.aria.floor import floor_from_head
    fpath = head_path.parent / "floor.json"
    if fpath.is_file():
        try:
            doc = json.loads(fpath.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise InputFileError(f"is not readable JSON ({e})", path=fpath) from None
        h = doc.get("height_m") if isinstance(doc, dict) else None
        if not isinstance(h, (int, float)) or isinstance(h, bool) or not np.isfinite(h):
            raise InputFileError("missing or not a number", path=fpath, field="height_m")
        return float(h), {"source": str(fpath.relative_to(session)),
                          "method": str(doc.get("method", ""))}
    z = head_z[np.isfinite(head_z)]
    if z.size == 0:
        raise _missing(session, "has no valid head pose to place the floor", "import Aria/MPS "
                       "data with a valid trajectory")
    if skeleton is not None and skeleton.source in ("estimator", "smplh", "fitted"):
        # a measured body: its own upright eye height, not a population ratio
        from roshi_engine.aria.floor import FloorConfig
        eye = _skeleton_eye_height_m(skeleton)
        h = float(np.quantile(z, FloorConfig().head_quantile) - eye)
        return h, {"source": "head_height", "method": "head_height_skeleton", "eye_height_m": eye}
    est = floor_from_head(z, subject_height_m=subject_height_m)
    return est.height_m, {"source": "head_height", "method": est.method}


def estimator_skeleton(session_dir: str | Path, height_m: float | None = None,
                       min_frames: int = 10) -> Skeleton | None:
    """The skeleton refined from the session's body-estimator output, or None without one.

    Reads `imports/roshi_reference/body_estimator.npz` (R_C_B (N,22,3,3) global bone rotations
    and joints_C (N,22,3) camera-frame joints, `ingest.roshi_import` layout) and returns
    `skeleton_from_posed_joints` over the frames where both are finite (at least `min_frames`)."""
    from roshi_engine.body.skeleton import skeleton_from_posed_joints
    path = Path(session_dir) / "imports" / "roshi_reference" / "body_estimator.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if "R_C_B" not in z.files or "joints_C" not in z.files:
                return None
            R, J = np.asarray(z["R_C_B"], np.float64), np.asarray(z["joints_C"], np.float64)
    except (OSError, ValueError):
        return None
    if R.ndim != 4 or R.shape[1:] != (22, 3, 3) or J.shape != R.shape[:2] + (3,):
        return None
    ok = np.all(np.isfinite(R), axis=(1, 2, 3)) & np.all(np.isfinite(J), axis=(1, 2))
    if int(ok.sum()) < min_frames:
        return None
    return skeleton_from_posed_joints(J[ok], R[ok], height_m=height_m, source="estimator")


def load_pose_inputs(session_dir: str | Path, *, rate_hz: float = 30.0,
                     skeleton: Skeleton | None = None,
                     max_gap_s: float = MAX_GAP_S) -> PoseInputs:
    """Read a session into `PoseInputs` (module docstring for every step).

    Args:
        session_dir: the session folder.
        rate_hz: the grid rate (Hz); the head trajectory is resampled if it was imported at
            another rate.
        skeleton: the body; default `default_skeleton(subject height or 1.75 m)`.
        max_gap_s: IMU samples farther apart than this are not interpolated between (s).
    """
    from roshi_engine.calibration.store import calibration_at, list_versions, load_version
    from roshi_engine.session.reader import open_session
    from roshi_engine.sync.align import split_by_tracker

    session = Path(session_dir)
    sess = open_session(session)
    versions = list_versions(session)
    if not versions:
        raise _missing(session, "has no calibration version",
                       f"run roshi calibrate {session} first")
    head_path, head = _head(session, rate_hz)
    grid = np.asarray(head.t_utc_ns, np.int64)
    if grid.size == 0:
        raise InputFileError("has no poses", path=head_path)
    head_valid = np.asarray(head.valid, bool) & np.all(np.isfinite(head.Ts_world_cpf), axis=1)
    T_world_cpf = np.where(head_valid[:, None], np.asarray(head.Ts_world_cpf, np.float64), np.nan)

    off = imu_offset_ns(sess.manifest)
    streams = split_by_tracker(sess.samples())
    if not streams:
        raise _missing(session, "has no IMU samples (samples.arrow is empty)",
                       "record or import a take first")
    seg_of = sess.trackers
    tid_of: dict[str, int] = {}
    for tid in sorted(streams):
        seg = seg_of.get(tid)
        if seg in SEGMENTS and seg not in tid_of:
            tid_of[seg] = tid
    if "pelvis" not in tid_of:
        raise _missing(session, "has no samples of a pelvis tracker (the manifest's tracker map "
                       "names no tracker with samples 'pelvis')",
                       "the pelvis tracker sets the IMU world; record it")

    cal_cache: dict[int, Any] = {}

    def mounts(v: int, tid: int) -> tuple[np.ndarray, np.ndarray] | None:
        if v not in cal_cache:
            cal_cache[v] = load_version(session, v)
        cal = cal_cache[v]
        R_B_S, R_Wp_Wi = cal.R_B_S.get(tid), cal.R_Wp_Wi.get(tid)
        if R_B_S is None or R_Wp_Wi is None or not (np.all(np.isfinite(R_B_S))
                                                     and np.all(np.isfinite(R_Wp_Wi))):
            return None
        return matrix_to_quat(R_B_S), matrix_to_quat(R_Wp_Wi)

    T = grid.shape[0]
    q_Wp_B = np.full((T, 9, 4), np.nan)
    bone_valid = np.zeros((T, 9), bool)
    uncalibrated: list[str] = []
    max_gap_ns = int(round(max_gap_s * 1e9))
    for k, seg in enumerate(SEGMENTS):
        if seg not in tid_of:
            continue
        tid = tid_of[seg]
        t_raw, q_raw, _ = streams[tid]
        ver = calibration_at(session, t_raw)
        q_bone = np.full(q_raw.shape, np.nan)
        any_cal = False
        for v in np.unique(ver):
            if v <= 0:
                continue
            m = mounts(int(v), tid)
            if m is None:
                continue
            sel = ver == v
            q_bone[sel] = apply_calibration(q_raw[sel], m[0], m[1])
            any_cal = True
        if not any_cal:
            uncalibrated.append(seg)
            continue
        q_g, ok = resample_bone_quats(t_raw + off, q_bone, grid, max_gap_ns=max_gap_ns)
        q_Wp_B[:, k], bone_valid[:, k] = q_g, ok
    if "pelvis" in uncalibrated:
        raise _missing(session, "has no calibration of the pelvis tracker in any version",
                       f"run roshi calibrate {session} with the pelvis tag visible")

    R_Wp_B = np.full((T, 9, 3, 3), np.nan)
    R_Wp_B[bone_valid] = quat_to_matrix(q_Wp_B[bone_valid])
    both = bone_valid[:, 0] & head_valid
    if not both.any():
        from roshi_engine.session.manifest import utc_iso
        t_imu = streams[tid_of["pelvis"]][0] + off
        h = grid[head_valid] if head_valid.any() else grid
        raise _missing(session, "the pelvis tracker's calibrated samples "
                       f"({utc_iso(int(t_imu[0]))} to {utc_iso(int(t_imu[-1]))}) and the head "
                       f"trajectory ({utc_iso(int(h[0]))} to {utc_iso(int(h[-1]))}) do not "
                       "overlap in time", "check the take and the imported head trajectory "
                       "(roshi info, roshi sync)")
    try:
        yaw, heading = estimate_world_yaw(R_Wp_B[both, 0], quat_to_matrix(T_world_cpf[both, :4]))
    except ValueError as e:
        raise _missing(session, f"cannot align the pelvis IMU world with the SLAM world: {e} "
                       "where the pelvis tracker and the head trajectory overlap",
                       "check that the head trajectory and the IMU take overlap in UTC "
                       "(roshi sync)") from None
    R_world_Wp = _yaw_matrix(yaw)
    R_world_B = np.einsum("ij,tkjl->tkil", R_world_Wp, R_Wp_B)

    use = head_valid & bone_valid.any(axis=1)
    idx = np.flatnonzero(use)
    if idx.size == 0:  # unreachable after the heading estimate; kept as a guard
        raise _missing(session, "IMU samples and the head trajectory do not overlap in time",
                       "check the UTC ranges (roshi info, roshi sync)")
    a, b = int(idx[0]), int(idx[-1]) + 1
    sl = slice(a, b)
    cal_ver = calibration_at(session, grid[sl] - off)

    subject_h = (sess.manifest.get("subject") or {}).get("height_m")
    subject_h = float(subject_h) if isinstance(subject_h, (int, float)) else None
    sk = skeleton if skeleton is not None else estimator_skeleton(session, subject_h)
    if sk is None:
        sk = default_skeleton(subject_h or 1.75)
    floor_z, floor_info = _floor(session, head_path, T_world_cpf[head_valid, 6], subject_h, sk)
    info = {
        "imu_offset_ns": off,
        "heading": heading,
        "floor": floor_info,
        "head": {"path": str(head_path.relative_to(session)), "source": head.source,
                 "valid_fraction": float(head_valid[sl].mean())},
        "trackers": {seg: int(tid) for seg, tid in tid_of.items()},
        "uncalibrated_segments": uncalibrated,
        "missing_segments": [s for s in SEGMENTS if s not in tid_of],
        "bone_valid_fraction": {s: float(bone_valid[sl, k].mean())
                                for k, s in enumerate(SEGMENTS)},
        "max_gap_s": float(max_gap_s),
    }
    return PoseInputs(t_ns=grid[sl].copy(), R_world_B=R_world_B[sl].copy(),
                      bone_valid=bone_valid[sl].copy(), T_world_cpf=T_world_cpf[sl].copy(),
                      head_valid=head_valid[sl].copy(), floor_z=float(floor_z),
                      R_world_Wp=R_world_Wp, calibration_versions=cal_ver.astype(np.int64),
                      skeleton=sk, session_dir=str(session), info=info)
