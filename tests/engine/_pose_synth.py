"""Exact synthetic takes for the pose-stage tests: a known body motion, the IMU readings it gives
(through known mounts R_B_S and IMU worlds), a calibration version holding the true values, a
30 Hz head trajectory from the same motion and a floor.

The motion (SMPL convention, SLAM world Z up):
- pelvis: heading yaw(t) (turning), optionally pitched forward/back (`tilt`);
- spine1..head: identity (`spine="identity"`), or a forward/back bend b(t) about the body x axis
  shared as `exp(w_i b x)` with the imu-root weights (`spine="chain"`);
- hips, knees, shoulders, elbows: sinusoids about fixed axes; other joints identity;
- root: a walk on a circle at a fixed height.
The IMU world of the pelvis is the SLAM world yawed by -`yaw_deg` (R_world_Wp = Rz(yaw_deg));
tracker i's IMU world differs from the pelvis IMU world by a yaw (R_Wp_Wi).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from roshi_engine.body.fk import cpf_pose, fk_numpy
from roshi_engine.body.skeleton import Skeleton, default_skeleton
from roshi_engine.geometry.so3 import (matrix_to_quat, quat_to_matrix, random_quat, so3_exp)
from roshi_engine.link.segments import SEGMENTS
from roshi_engine.pose.inputs import SEGMENT_JOINTS
from roshi_engine.pose.methods.imu_baselines import DEFAULT_SPINE_WEIGHTS, SPINE_CHAIN

T0 = 1_760_000_000_000_000_000
R_CANON = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""Body frame (x left, y up, z forward) -> world (Z up) for a body facing world +X."""


def rz(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, -s, s, c, 1.0
    return R


def rot(axis, angle: np.ndarray) -> np.ndarray:
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    return so3_exp(np.asarray(angle, np.float64)[..., None] * axis)


def truth_motion(t_s: np.ndarray, *, tilt: bool, spine: str, floor_z: float,
                 skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R_world_root (N,3,3), t_world_root (N,3), R_local (N,21,3,3)) at times `t_s`."""
    t = np.asarray(t_s, np.float64)
    N = t.shape[0]
    yaw = 0.4 * t + 0.3 * np.sin(0.7 * t)
    R_root = rz(yaw) @ R_CANON
    if tilt:
        R_root = R_root @ rot([1, 0, 0], 0.35 * np.sin(0.9 * t) + 0.1)
    L = np.broadcast_to(np.eye(3), (N, 21, 3, 3)).copy()
    limbs = {1: ([1, 0.2, 0], 0.6, 1.3), 2: ([1, -0.1, 0.1], -0.5, 1.1),
             4: ([1, 0, 0], 0.7, 1.7), 5: ([1, 0, 0], 0.5, 1.9),
             16: ([0, 0.3, 1], 0.8, 0.9), 17: ([0.1, 0.2, -1], 0.7, 1.2),
             18: ([0, -1, 0], 0.9, 1.5), 19: ([0, 1, 0], 0.6, 1.4)}
    for j, (axis, amp, w) in limbs.items():
        L[:, j - 1] = rot(axis, amp * np.sin(w * t + j))
        if j in (4, 5):  # knees bend one way
            L[:, j - 1] = rot(axis, amp * (1.0 + np.sin(w * t + j)) / 2)
    if spine == "chain":
        bend = 0.5 * np.sin(0.6 * t)
        for j, wt in zip(SPINE_CHAIN, DEFAULT_SPINE_WEIGHTS):
            L[:, j - 1] = rot([1, 0, 0], wt * bend)
    from roshi_engine.body.skeleton import pelvis_height_m
    h = pelvis_height_m(skeleton)
    t_root = np.stack([1.5 * np.cos(0.2 * t), 1.5 * np.sin(0.2 * t),
                       np.full(N, floor_z + h)], axis=-1)
    return R_root, t_root, L


@dataclass
class SynthTake:
    path: Path
    skeleton: Skeleton
    t_head_ns: np.ndarray
    """(H,) the head grid."""
    joints: np.ndarray
    """(H, 22, 3) true joints on the head grid."""
    R_world_B: np.ndarray
    """(H, 22, 3, 3) true global rotations."""
    R_local: np.ndarray
    T_world_root: np.ndarray
    T_world_cpf: np.ndarray
    yaw_deg: float
    floor_z: float
    R_B_S: dict[int, np.ndarray]
    R_Wp_Wi: dict[int, np.ndarray]


def _calibration_result(R_B_S: dict[int, np.ndarray], R_Wp_Wi: dict[int, np.ndarray]):
    from roshi_engine.calibration.quality import TrackerQuality
    from roshi_engine.calibration.solve import CalibrationResult, TrackerCalibration
    trackers = {}
    for tid in sorted(R_B_S):
        trackers[tid] = TrackerCalibration(
            tracker_id=tid, segment=SEGMENTS[tid - 1], tag_id=tid - 1, R_B_S=R_B_S[tid],
            R_Wp_Wi=R_Wp_Wi[tid], R_Wp_Wi_heading=R_Wp_Wi[tid], heading_deg=0.0, tilt_deg=0.0,
            num_samples=100, inlier_ratio=1.0, dispersion_deg=0.5, num_heading_samples=100,
            heading_inlier_ratio=1.0, heading_dispersion_deg=0.5,
            quality=TrackerQuality("pass"))
    return CalibrationResult(trackers=trackers, pelvis_tracker_id=1)


def write_synth_session(path: Path, *, duration_s: float = 6.0, imu_hz: float = 90.0,
                        yaw_deg: float = 35.0, tilt: bool = False, spine: str = "identity",
                        floor_z: float = -1.2, seed: int = 0, calibrate: bool = True,
                        head: bool = True, slip_at_s: float | None = None,
                        imu_offset_ns: int = 0, drop: dict[int, tuple[float, float]] | None = None,
                        skeleton: Skeleton | None = None, floor_file: bool = True,
                        uncalibrated: tuple[int, ...] = ()) -> SynthTake:
    """Write a synthetic session at `path` (module docstring).

    imu_hz: a multiple of 30 puts IMU samples exactly on the head grid (exact tests).
    slip_at_s: the mounts change at this time (s from the start) and a 2nd calibration version
      holds the new ones from then on.
    imu_offset_ns: sample times are written shifted by -offset and the manifest says to apply
      +offset (extra.sync.applied.imu_to_aria_ns).
    drop: tracker id -> (start_s, end_s) with no samples.
    uncalibrated: tracker ids left unsolved (null) in the calibration.
    """
    from roshi_engine.aria.head import HeadTrajectory, head_to_table, time_grid
    from roshi_engine.calibration.store import add_version
    from roshi_engine.ingest.report import write_arrow_table
    from roshi_engine.link.profile import reference_profile
    from roshi_engine.link.samples import SampleBatch
    from roshi_engine.session.manifest import read_manifest, write_manifest
    from roshi_engine.session.recorder import SessionRecorder

    sk = skeleton or default_skeleton(1.75)
    rng = np.random.default_rng(seed)
    R_world_Wp = rz(np.deg2rad(yaw_deg))
    R_B_S = {tid: quat_to_matrix(random_quat(rng)) for tid in range(1, 10)}
    R_B_S2 = {tid: quat_to_matrix(random_quat(rng)) for tid in range(1, 10)}
    R_Wp_Wi = {tid: (np.eye(3) if tid == 1 else rz(rng.uniform(-np.pi, np.pi)))
               for tid in range(1, 10)}

    # IMU samples (from 0.3 s before the head starts to 0.3 s after it ends)
    n_imu = int(round((duration_s + 0.6) * imu_hz))
    t_imu = T0 - 300_000_000 + np.round(np.arange(n_imu) * 1e9 / imu_hz).astype(np.int64)
    ts = (t_imu - T0) / 1e9
    R_root, t_root, L = truth_motion(ts, tilt=tilt, spine=spine, floor_z=floor_z, skeleton=sk)
    _, G = fk_numpy(R_root, t_root, L, sk.offsets_m)
    P = reference_profile()
    rec = SessionRecorder.create(path, profile=P, protocol="binary", port="test",
                                 timestamps={"method": "device-clock"},
                                 utc_clock=lambda: int(t_imu[0]))
    parts = []
    for tid in range(1, 10):
        j = SEGMENT_JOINTS[tid - 1]
        late = (ts >= slip_at_s) if slip_at_s is not None else np.zeros(n_imu, bool)
        mount = np.where(late[:, None, None], R_B_S2[tid], R_B_S[tid])
        # R_Wi_S = R_Wp_Wi^T R_Wp_W R_W_B R_B_S
        R_Wi_S = R_Wp_Wi[tid].T @ R_world_Wp.T @ G[:, j] @ mount
        keep = np.ones(n_imu, bool)
        if drop and tid in drop:
            a, b = drop[tid]
            keep &= ~((ts >= a) & (ts < b))
        b_ = SampleBatch.empty(int(keep.sum()))
        b_.tracker_id[:] = tid
        b_.t_utc_ns[:] = t_imu[keep] - imu_offset_ns
        b_.t_arrival_ns[:] = t_imu[keep] - imu_offset_ns + 2_000_000
        b_.seq[:] = np.flatnonzero(keep)
        b_.quat_wxyz[:] = matrix_to_quat(R_Wi_S[keep])
        parts.append(b_)
    rec.write_samples(SampleBatch.concat(parts))
    rec.close()
    if calibrate:
        def solved(d):
            return {t: (np.full((3, 3), np.nan) if t in uncalibrated else R) for t, R in d.items()}
        add_version(path, _calibration_result(solved(R_B_S), solved(R_Wp_Wi)), method="pose")
        if slip_at_s is not None:
            add_version(path, _calibration_result(solved(R_B_S2), solved(R_Wp_Wi)),
                        method="pose", applies_from_ns=T0 + int(slip_at_s * 1e9) - imu_offset_ns)
    if imu_offset_ns:
        m = read_manifest(path)
        m.setdefault("extra", {}).setdefault("sync", {})["applied"] = {
            "imu_to_aria_ns": int(imu_offset_ns)}
        write_manifest(path, m)

    # head trajectory on the 30 Hz grid
    grid = time_grid(T0, T0 + int(duration_s * 1e9), 30.0)
    tg = (grid - T0) / 1e9
    R_root_h, t_root_h, L_h = truth_motion(tg, tilt=tilt, spine=spine, floor_z=floor_z,
                                           skeleton=sk)
    J_h, G_h = fk_numpy(R_root_h, t_root_h, L_h, sk.offsets_m)
    T_cpf = cpf_pose(G_h, J_h, sk.T_head_cpf)
    if head:
        valid = np.ones(grid.shape[0], bool)
        traj = HeadTrajectory(t_utc_ns=grid, Ts_world_cpf=T_cpf, quality=valid.astype(np.float32),
                              valid=valid, source="synthetic", rate_hz=30.0, max_gap_s=0.05)
        (path / "imports" / "aria").mkdir(parents=True, exist_ok=True)
        write_arrow_table(path / "imports" / "aria" / "head_trajectory.arrow", head_to_table(traj))
        if floor_file:
            (path / "imports" / "aria" / "floor.json").write_text(json.dumps(
                {"height_m": floor_z, "method": "synthetic"}))
    T_root = np.concatenate([matrix_to_quat(R_root_h), t_root_h], axis=-1)
    return SynthTake(path=path, skeleton=sk, t_head_ns=grid, joints=J_h, R_world_B=G_h,
                     R_local=L_h, T_world_root=T_root, T_world_cpf=T_cpf, yaw_deg=yaw_deg,
                     floor_z=floor_z, R_B_S=R_B_S, R_Wp_Wi=R_Wp_Wi)


def replace_head_valid(take: SynthTake, invalid: slice) -> None:
    """Rewrite the take's head trajectory with frames `invalid` marked invalid (NaN)."""
    from roshi_engine.aria.head import HeadTrajectory, head_to_table
    from roshi_engine.ingest.report import write_arrow_table
    valid = np.ones(take.t_head_ns.shape[0], bool)
    valid[invalid] = False
    T = np.where(valid[:, None], take.T_world_cpf, np.nan)
    traj = HeadTrajectory(t_utc_ns=take.t_head_ns, Ts_world_cpf=T,
                          quality=valid.astype(np.float32), valid=valid, source="synthetic",
                          rate_hz=30.0, max_gap_s=0.05)
    write_arrow_table(take.path / "imports" / "aria" / "head_trajectory.arrow",
                      head_to_table(traj))


__all__ = ["T0", "R_CANON", "SynthTake", "write_synth_session", "replace_head_valid",
           "truth_motion", "rz", "rot"]
