"""What the suit, the phone camera, the body estimator and the glasses would record of a motion.

Pure array generators used by `evaluation.synth` (no files). Times are seconds from the take
start; motions are `motion_source.GroundTruthMotion` in the synthetic SLAM world (Z up).

- Mounts (`wearable_mounts`): each tracker sits on the surface of its limb with the AprilTag
  facing outward: the tag's outward normal (−z of the AprilTag tag frame) is perpendicular to
  the bone, at a random angle around it (front to lateral side; pelvis: the front of the belt),
  tilted by a few degrees, with a uniformly random roll about the normal. `R_B_T` (9, 3, 3);
  `R_B_S = R_B_T R_T_S` with the profile's R_T_S. The tag centre is `tag_offsets_B` in the bone
  frame: halfway down the bone, one limb radius out.
- IMU (`imu_samples`): per tracker, samples at the profile rate with a random phase and timing
  jitter; readings by `link.imu_model.ImuBank` (random heading `R_Wi_W(t) = yaw(psi_i + drift_i
  t)`, orientation noise, gyro from the slerp path, accel of the sensor point), so
  `R_Wi_S(t) = R_Wi_W(t) R_W_B(t) R_B_S · noise`; then random dropouts, one burst gap, and PC
  arrival times batched by the read period (`ingest.reference_writer.batch_arrivals`).
- Camera (`still_camera`): a still phone camera (OpenCV frame) facing the subject (beside the
  path of a walk), beyond the area the pelvis covers during the calibration segment, looking at
  it.
- Tags (`tag_detections`): `R_C_T = R_C_W R_W_B R_B_T · noise`, centre = the tag point in the
  camera frame + noise; detected only when the tag faces the camera (normal within
  `max_view_deg` of the line of sight), is in front of it, inside the image, closer than
  `max_distance_m`, and not randomly missed.
- Body estimator (`body_estimates`): R_C_B of all 22 joints with independent noise per bone, as
  LOCAL rotations with joint 0 in the camera frame (the reference's layout), camera-frame joints.
- Head (`head_trajectory`): T_world_cpf from the head joint (`body.fk.cpf_pose`), resampled to
  the MPS rate (slerp / linear), with smooth SLAM drift noise (random knots every
  `SLAM_NOISE_KNOT_S`, linearly interpolated) in position and rotation; T_world_device =
  T_world_cpf · T_device_cpf⁻¹.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roshi_engine.body import topology as smpl
from roshi_engine.evaluation.motion_source import GroundTruthMotion
from roshi_engine.geometry.se3 import se3_compose, se3_inverse
from roshi_engine.geometry.so3 import (matrix_to_quat, quat_conjugate, quat_multiply,
                                       quat_normalize, quat_slerp, quat_to_matrix,
                                       quat_to_rotvec, rotvec_to_quat, so3_exp)
from roshi_engine.ingest.reference_writer import CameraSpec, batch_arrivals
from roshi_engine.link.imu_model import ImuBank, ImuNoiseConfig
from roshi_engine.link.samples import SampleBatch
from roshi_engine.link.segments import SEGMENTS

__all__ = [
    "SEGMENT_JOINTS",
    "SLAM_NOISE_KNOT_S",
    "noise_rotations",
    "sample_rotations",
    "sample_positions",
    "wearable_mounts",
    "tag_offsets_B",
    "ImuStreams",
    "imu_samples",
    "still_camera",
    "tag_detections",
    "body_estimates",
    "head_trajectory",
]

SEGMENT_JOINTS: tuple[int, ...] = tuple(smpl.SEGMENT_TO_JOINT[s] for s in SEGMENTS)
"""SMPL joint of each of the nine tracked segments, in tracker order (ids 1..9)."""
SLAM_NOISE_KNOT_S = 0.5
"""Spacing (s) of the random knots of the smooth SLAM noise."""

# Per segment: (limb radius m, fraction of the bone length down the bone, azimuth range deg of
# the tag normal around the bone, measured from the body front (+z) toward the lateral side).
_MOUNT_SITES: dict[str, tuple[float, float, tuple[float, float]]] = {
    "pelvis": (0.13, 0.0, (-35.0, 35.0)),
    "left_upper_arm": (0.05, 0.5, (-20.0, 80.0)),
    "right_upper_arm": (0.05, 0.5, (-20.0, 80.0)),
    "left_forearm": (0.04, 0.5, (-20.0, 80.0)),
    "right_forearm": (0.04, 0.5, (-20.0, 80.0)),
    "left_thigh": (0.08, 0.5, (-20.0, 80.0)),
    "right_thigh": (0.08, 0.5, (-20.0, 80.0)),
    "left_shin": (0.055, 0.45, (-20.0, 80.0)),
    "right_shin": (0.055, 0.45, (-20.0, 80.0)),
}
_MOUNT_TILT_DEG = 8.0
_CHILD = {smpl.PELVIS: smpl.SPINE1, smpl.LEFT_SHOULDER: smpl.LEFT_ELBOW,
          smpl.RIGHT_SHOULDER: smpl.RIGHT_ELBOW, smpl.LEFT_ELBOW: smpl.LEFT_WRIST,
          smpl.RIGHT_ELBOW: smpl.RIGHT_WRIST, smpl.LEFT_HIP: smpl.LEFT_KNEE,
          smpl.RIGHT_HIP: smpl.RIGHT_KNEE, smpl.LEFT_KNEE: smpl.LEFT_ANKLE,
          smpl.RIGHT_KNEE: smpl.RIGHT_ANKLE}


def noise_rotations(rng: np.random.Generator, shape: int | tuple[int, ...], rms_deg: float
                    ) -> np.ndarray:
    """`(*shape, 3, 3)` random rotations exp(v) with RMS angle `rms_deg`: v ~ N(0, σ² I),
    σ = rms_deg / √3 per axis (deg → rad)."""
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    if rms_deg <= 0:
        return np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
    return so3_exp(rng.normal(0.0, np.deg2rad(rms_deg) / np.sqrt(3.0), shape + (3,)))


# ---------------------------------------------------------------------------------------------
# sampling a motion at arbitrary times


def _segment(n_frames: int, fps: float, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = np.clip(np.asarray(t_s, np.float64) * fps, 0.0, n_frames - 1.0)
    k = np.minimum(np.floor(u).astype(np.int64), n_frames - 2)
    return k, u - k


def sample_rotations(q: npt.ArrayLike, fps: float, t_s: npt.ArrayLike
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Rotations `(T, 4)` wxyz at frames k / fps, sampled at `t_s` (N,) s (clamped to the
    clip): the slerp path `(N, 4)` and its world-frame angular velocity `(N, 3)` rad/s
    (constant between frames: log(q[k+1] q[k]⁻¹) · fps)."""
    q = np.asarray(q, np.float64)
    k, f = _segment(q.shape[0], fps, np.asarray(t_s))
    q0, q1 = q[k], q[k + 1]
    omega = quat_to_rotvec(quat_multiply(q1, quat_conjugate(q0))) * fps
    return quat_slerp(q0, q1, f), omega


def sample_positions(p: npt.ArrayLike, fps: float, t_s: npt.ArrayLike) -> np.ndarray:
    """Positions `(T, ..., 3)` at frames k / fps, linearly interpolated at `t_s` (N,) s."""
    p = np.asarray(p, np.float64)
    k, f = _segment(p.shape[0], fps, np.asarray(t_s))
    f = f.reshape(f.shape + (1,) * (p.ndim - 1))
    return p[k] * (1.0 - f) + p[k + 1] * f


# ---------------------------------------------------------------------------------------------
# mounts


def wearable_mounts(rng: np.random.Generator, R_T_S: npt.ArrayLike) -> tuple[np.ndarray,
                                                                               np.ndarray]:
    """(R_B_T (9, 3, 3), R_B_S (9, 3, 3)) of trackers worn on the nine segments (module
    docstring). R_T_S: (3, 3) or (9, 3, 3) sensor → tag rotations of the tracker models."""
    R_T_S = np.broadcast_to(np.asarray(R_T_S, np.float64), (len(SEGMENTS), 3, 3))
    R_B_T = np.empty((len(SEGMENTS), 3, 3))
    for i, seg in enumerate(SEGMENTS):
        j = SEGMENT_JOINTS[i]
        _, _, (lo, hi) = _MOUNT_SITES[seg]
        axis = smpl.TPOSE_BONE_DIRECTIONS[j]
        front = np.array([0.0, 0.0, 1.0])
        if j == smpl.PELVIS:
            lateral = np.array([1.0, 0.0, 0.0])
        elif "arm" in seg:
            lateral = np.array([0.0, 1.0, 0.0])  # the top of the T-pose arm: lateral arms-down
        else:
            lateral = np.array([1.0, 0.0, 0.0]) if seg.startswith("left") else \
                np.array([-1.0, 0.0, 0.0])
        az = np.deg2rad(rng.uniform(lo, hi))
        n = np.cos(az) * front + np.sin(az) * lateral  # outward normal, perpendicular to `axis`
        z_T = -n  # the AprilTag z axis points into the tag
        x0 = np.cross(axis, z_T)
        x0 /= np.linalg.norm(x0)
        roll = rng.uniform(-np.pi, np.pi)
        x_T = np.cos(roll) * x0 + np.sin(roll) * np.cross(z_T, x0)
        R = np.stack([x_T, np.cross(z_T, x_T), z_T], axis=1)
        R_B_T[i] = noise_rotations(rng, (), _MOUNT_TILT_DEG) @ R
    return R_B_T, R_B_T @ R_T_S


def tag_offsets_B(skeleton_offsets_m: npt.ArrayLike, R_B_T: npt.ArrayLike) -> np.ndarray:
    """(9, 3) tag centres (≈ sensor positions) in each segment's bone frame, metres: a fraction
    of the bone down from the joint plus one limb radius along the tag's outward normal."""
    off = np.asarray(skeleton_offsets_m, np.float64)
    R_B_T = np.asarray(R_B_T, np.float64)
    out = np.empty((len(SEGMENTS), 3))
    for i, seg in enumerate(SEGMENTS):
        j = SEGMENT_JOINTS[i]
        radius, along, _ = _MOUNT_SITES[seg]
        length = float(np.linalg.norm(off[_CHILD[j]]))
        out[i] = along * length * smpl.TPOSE_BONE_DIRECTIONS[j] - radius * R_B_T[i][:, 2]
    return out


# ---------------------------------------------------------------------------------------------
# IMU


@dataclass(frozen=True)
class ImuStreams:
    """The nine trackers' samples and the truth behind them."""

    samples: SampleBatch
    """Samples in CSV order (by arrival, then tracker id): t_arrival_ns = batched PC arrival,
    t_utc_ns = the true sample time, quat_wxyz = R_Wi_S, gyro (rad/s), accel (m/s²), battery."""
    psi0_rad: np.ndarray
    """(9,) heading of each tracker's world at t = 0: R_Wi_W(0) = yaw(psi0)."""
    drift_rad_per_s: np.ndarray
    """(9,) heading drift rate: R_Wi_W(t) = yaw(psi0 + drift t)."""
    dropped: int
    """Samples removed by random dropouts."""
    gap: dict
    """The burst gap: {"tracker_id", "t_start_s", "duration_s", "samples"} (empty if none)."""


def imu_samples(rng: np.random.Generator, motion: GroundTruthMotion, R_B_S: np.ndarray,
                sensor_B: np.ndarray, *, t0_utc_ns: int, rate_hz: float, noise_deg: float,
                drift_deg_per_min: float, jitter_ms: float, dropout_rate: float,
                burst_gap_s: float, gap_after_s: float, read_period_ms: float,
                latency_ms: float, noise_scale: float = 1.0) -> ImuStreams:
    """The nine trackers' IMU samples over the whole motion (module docstring).

    R_B_S (9, 3, 3) mounts; sensor_B (9, 3) sensor points in the bone frames (for the accel);
    noise_deg: RMS angle of the white orientation noise; the gap starts at a random time after
    `gap_after_s`. Gyro/accel noise and bias follow `ImuNoiseConfig` defaults times noise_scale."""
    n_trk = len(SEGMENTS)
    dur = motion.duration_s
    d = ImuNoiseConfig()
    bank = ImuBank(n_trk, ImuNoiseConfig(
        orientation_noise_deg=noise_deg / np.sqrt(3.0), heading_drift_deg_per_min=drift_deg_per_min,
        gyro_noise_rps=d.gyro_noise_rps * noise_scale, gyro_bias_rps=d.gyro_bias_rps * noise_scale,
        accel_noise_mps2=d.accel_noise_mps2 * noise_scale, random_mount=False,
        random_heading=True), seed=int(rng.integers(2**31)))
    period = 1.0 / rate_hz
    n_per = int(np.floor(dur * rate_hz)) + 1
    q_W_B_all = matrix_to_quat(motion.R_world_B[:, list(SEGMENT_JOINTS)])  # (T, 9, 4)
    p_sensor = motion.joints_world[:, list(SEGMENT_JOINTS)] + np.einsum(
        "tkij,kj->tki", motion.R_world_B[:, list(SEGMENT_JOINTS)], sensor_B)
    acc = np.gradient(np.gradient(p_sensor, 1.0 / motion.fps, axis=0), 1.0 / motion.fps, axis=0)
    q_B_S = matrix_to_quat(R_B_S)
    batches = []
    for i in range(n_trk):
        t = rng.uniform(0.0, period) + np.arange(n_per) * period
        t = t + np.clip(rng.normal(0.0, jitter_ms * 1e-3, n_per), -0.4 * period, 0.4 * period)
        t = t[(t >= 0.0) & (t <= dur)]
        q_W_B, omega = sample_rotations(q_W_B_all[:, i], motion.fps, t)
        a_W = sample_positions(acc[:, i], motion.fps, t)
        idx = np.full(t.size, i)
        r = bank.measure(idx, t, quat_multiply(q_W_B, q_B_S[i]), omega, a_W, rng)
        b = SampleBatch.empty(t.size)
        b.tracker_id[:] = i + 1
        b.t_utc_ns = t0_utc_ns + np.round(t * 1e9).astype(np.int64)
        b.quat_wxyz = quat_normalize(r.quat_wxyz)
        b.gyro_rps = r.gyro_rps.astype(np.float32)
        b.accel_mps2 = r.accel_mps2.astype(np.float32)
        b.battery_pct = (rng.uniform(70, 100) - 10.0 * t / 3600.0).astype(np.float32)
        batches.append(b)
    s = SampleBatch.concat(batches)
    keep = rng.random(len(s)) >= dropout_rate
    dropped = int((~keep).sum())
    gap: dict = {}
    if burst_gap_s > 0 and dur - gap_after_s > burst_gap_s + 0.5:
        tid = int(rng.integers(1, n_trk + 1))
        g0 = float(rng.uniform(gap_after_s, dur - burst_gap_s - 0.5))
        t_rel = (s.t_utc_ns - t0_utc_ns) / 1e9
        in_gap = (s.tracker_id == tid) & (t_rel >= g0) & (t_rel < g0 + burst_gap_s)
        gap = {"tracker_id": tid, "t_start_s": round(g0, 6), "duration_s": float(burst_gap_s),
               "samples": int((in_gap & keep).sum())}
        keep &= ~in_gap
    s = s.take(keep)
    s.t_arrival_ns = batch_arrivals(s.t_utc_ns, int(round(read_period_ms * 1e6)),
                                    int(round(latency_ms * 1e6)))
    order = np.lexsort((s.t_utc_ns, s.tracker_id, s.t_arrival_ns))
    return ImuStreams(samples=s.take(order), psi0_rad=bank.psi0_rad.copy(),
                      drift_rad_per_s=bank.drift_rad_per_s.copy(), dropped=dropped, gap=gap)


# ---------------------------------------------------------------------------------------------
# camera, tags, body estimator


def still_camera(motion: GroundTruthMotion, n_frames: int, distance_m: float,
                 height_m: float = 1.3) -> tuple[np.ndarray, np.ndarray]:
    """(R_W_C (3, 3), p_W_C (3,)) of a still camera (OpenCV: x right, y down, z forward) watching
    the first `n_frames` frames, `height_m` above the floor, looking at the mean pelvis position.

    It stands `distance_m` beyond the pelvis's farthest excursion, on the side the subject faces
    at the start: in front of the subject when the pelvis stays within 0.5 m, else beside the
    main direction of travel (the principal axis of the pelvis path), so that a walk crosses the
    view instead of leaving it."""
    P = motion.joints_world[:max(1, n_frames), smpl.PELVIS]
    centre = P.mean(axis=0)
    d_xy = P[:, :2] - centre[:2]
    fwd = motion.R_world_B[0, smpl.PELVIS][:2, 2].copy()
    fwd = fwd / max(np.linalg.norm(fwd), 1e-9)
    if float(np.max(np.linalg.norm(d_xy, axis=1))) > 0.5:
        _, vecs = np.linalg.eigh(d_xy.T @ d_xy)
        side = np.array([-vecs[1, 1], vecs[0, 1]])  # perpendicular to the principal axis
        direction = side if float(side @ fwd) >= 0 else -side
    else:
        direction = fwd
    reach = float(np.max(d_xy @ direction))
    cam = centre.copy()
    cam[:2] += (max(reach, 0.0) + distance_m) * direction
    cam[2] = motion.floor_z + height_m
    z_c = centre - cam
    z_c /= np.linalg.norm(z_c)
    x_c = np.cross(z_c, [0.0, 0.0, 1.0])
    x_c /= np.linalg.norm(x_c)
    y_c = np.cross(z_c, x_c)
    return np.stack([x_c, y_c, z_c], axis=1), cam


def _frame_bones(motion: GroundTruthMotion, t_s: np.ndarray, joints: tuple[int, ...]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(R_W_B (F, J, 3, 3), p_W (F, J, 3)) of `joints` at times t_s (F,)."""
    q = matrix_to_quat(motion.R_world_B[:, list(joints)])  # (T, J, 4)
    tt = np.repeat(np.asarray(t_s, np.float64)[:, None], len(joints), axis=1)
    k, f = _segment(motion.num_frames, motion.fps, tt)
    jj = np.broadcast_to(np.arange(len(joints)), tt.shape)
    qf = quat_slerp(q[k, jj], q[k + 1, jj], f)
    p = sample_positions(motion.joints_world[:, list(joints)], motion.fps, t_s)
    return quat_to_matrix(qf), p


def tag_detections(rng: np.random.Generator, motion: GroundTruthMotion, frame_t_s: np.ndarray,
                   R_B_T: np.ndarray, tag_B: np.ndarray, R_W_C: np.ndarray, p_W_C: np.ndarray,
                   camera: CameraSpec, *, noise_deg: float, position_noise_m: float,
                   miss_rate: float, max_view_deg: float = 70.0, max_distance_m: float = 8.0
                   ) -> dict[str, np.ndarray]:
    """AprilTag detections of the nine tags in video frames at `frame_t_s` (F,) s: columns
    frame_index (D,) (index into the frames), tag_id (D,) (tracker id − 1), R_C_T (D, 3, 3),
    position (D, 3) metres (camera frame) — as `reference_writer.metadata_document` takes them."""
    R_W_B, p_J = _frame_bones(motion, frame_t_s, SEGMENT_JOINTS)  # (F, 9, ...)
    R_C_W = R_W_C.T
    R_W_T = R_W_B @ R_B_T  # (F, 9, 3, 3)
    p_W = p_J + np.einsum("fkij,kj->fki", R_W_B, tag_B)
    to_cam = p_W_C - p_W
    dist = np.linalg.norm(to_cam, axis=-1)
    n_W = -R_W_T[..., :, 2]
    facing = np.einsum("fki,fki->fk", n_W, to_cam) / np.maximum(dist, 1e-9)
    p_C = (p_W - p_W_C) @ R_C_W.T
    K = np.asarray(camera.K, np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (p_C @ K.T)[..., :2] / p_C[..., 2:3]
    inside = (p_C[..., 2] > 0.2) & (uv[..., 0] >= 0) & (uv[..., 0] < camera.width) & \
        (uv[..., 1] >= 0) & (uv[..., 1] < camera.height)
    seen = (facing > np.cos(np.deg2rad(max_view_deg))) & inside & (dist < max_distance_m)
    seen &= rng.random(seen.shape) >= miss_rate
    f_idx, k_idx = np.nonzero(seen)
    D = f_idx.size
    R_C_T = R_C_W @ R_W_T[f_idx, k_idx] @ noise_rotations(rng, D, noise_deg)
    pos = p_C[f_idx, k_idx] + rng.normal(0.0, position_noise_m, (D, 3))
    return {"frame_index": f_idx.astype(np.int64), "tag_id": k_idx.astype(np.int64),
            "R_C_T": R_C_T, "position": pos}


def body_estimates(rng: np.random.Generator, motion: GroundTruthMotion, frame_t_s: np.ndarray,
                   R_W_C: np.ndarray, p_W_C: np.ndarray, *, noise_deg: float,
                   joint_noise_m: float, miss_rate: float) -> dict[str, np.ndarray]:
    """The body estimator's output for video frames at `frame_t_s` (F,) s (each missed with
    probability `miss_rate`): frame_index (N,), joint_rotations (N, 22, 3, 3) LOCAL rotations
    (joint 0 = R_C_B of the pelvis), joints (N, 22, 3) camera-frame positions, cam_t (N, 3)
    (the pelvis in the camera frame) — `reference_writer.smpl_arrays` arguments."""
    keep = np.flatnonzero(rng.random(len(frame_t_s)) >= miss_rate)
    R_W_B, p_W = _frame_bones(motion, np.asarray(frame_t_s)[keep], tuple(range(smpl.NUM_JOINTS)))
    R_C_W = R_W_C.T
    R_C_B = R_C_W @ R_W_B @ noise_rotations(rng, R_W_B.shape[:2], noise_deg)
    R_local = R_C_B.copy()
    par = np.array(smpl.PARENTS[1:])
    R_local[:, 1:] = np.swapaxes(R_C_B[:, par], -1, -2) @ R_C_B[:, 1:]
    p_C = (p_W - p_W_C) @ R_C_W.T + rng.normal(0.0, joint_noise_m, p_W.shape)
    return {"frame_index": keep.astype(np.int64), "joint_rotations": R_local, "joints": p_C,
            "cam_t": p_C[:, smpl.PELVIS].copy()}


# ---------------------------------------------------------------------------------------------
# head


def _smooth_noise(rng: np.random.Generator, t_s: np.ndarray, std: float, dims: int
                  ) -> np.ndarray:
    """(N, dims) zero-mean noise of std `std`, linear between random knots every
    SLAM_NOISE_KNOT_S seconds."""
    if std <= 0 or t_s.size == 0:
        return np.zeros((t_s.size, dims))
    knots = np.arange(0.0, float(t_s[-1]) + 2 * SLAM_NOISE_KNOT_S, SLAM_NOISE_KNOT_S)
    vals = rng.normal(0.0, std, (knots.size, dims))
    return np.stack([np.interp(t_s, knots, vals[:, d]) for d in range(dims)], axis=1)


def head_trajectory(rng: np.random.Generator, motion: GroundTruthMotion, T_device_cpf: np.ndarray,
                    *, rate_hz: float, noise_m: float, noise_deg: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s (M,), T_world_device (M, 7), T_world_cpf_true (M, 7)) at `rate_hz` over the motion:
    the glasses' SLAM trajectory with smooth noise of std `noise_m` per axis and RMS angle
    `noise_deg` applied to the CPF (module docstring)."""
    from roshi_engine.body.fk import cpf_pose  # (imports torch: lazily)
    T_cpf = cpf_pose(motion.R_world_B, motion.joints_world, motion.skeleton.T_head_cpf)
    t = np.arange(0.0, motion.duration_s + 1e-9, 1.0 / rate_hz)
    q, _ = sample_rotations(T_cpf[:, :4], motion.fps, t)
    p = sample_positions(T_cpf[:, 4:], motion.fps, t)
    true = np.concatenate([q, p], axis=1)
    dq = rotvec_to_quat(_smooth_noise(rng, t, np.deg2rad(noise_deg) / np.sqrt(3.0), 3))
    noisy = np.concatenate([quat_multiply(dq, q), p + _smooth_noise(rng, t, noise_m, 3)], axis=1)
    T_world_device = se3_compose(noisy, se3_inverse(np.asarray(T_device_cpf, np.float64)))
    return t, T_world_device, true
