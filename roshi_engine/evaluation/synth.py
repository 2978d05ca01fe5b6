"""`roshi synth`: synthetic RoSHI sessions with ground truth, from real mocap or procedural motion.

From a ground-truth motion (`evaluation.motion_source`: a BVH clip, or the simulator's procedural
walk/squat/wave/mixed) this makes what the suit, the calibration phone and the Aria glasses would
have recorded (`evaluation.synth_sensors`), writes it as a RoSHI reference recording with the
existing writer (`ingest.reference_writer.write_reference_recording`) and, for a session, imports
it with the existing importer (`ingest.roshi_import.import_roshi_recording`), then saves the
ground truth as `<session>/gt.npz`:

    synthesize_take(motion, config) -> SynthTake                (arrays only)
    write_take_recording(take, out_dir, vrs=None) -> Path       (reference layout + gt.npz)
    synthesize_session(motion, session_dir, config) -> SynthOutcome   (import + gt.npz)
    synthesize_recording(motion, out_dir, config) -> SynthOutcome     (`--layout roshi`)
    load_motion(mocap=None, motion_kind=None, ...) -> GroundTruthMotion
    run_synth(...)                                                    (the CLI)

The take, in order of time (t = 0 is `config.t0_utc_ns`):
- a calibration segment of `calibration_s` seconds (for mocap by default prepended: the clip's
  first seconds played back and forth so the whole clip stays scored; `calibration_mode="head"`
  uses the clip's own first seconds instead; procedural motion starts earlier with squats,
  cross-faded into the motion). The subject stays on the spot (`motion_source.hold_in_place`: a
  walk becomes walking on the spot) and turns round once (`motion_source.turn_around`,
  `calibration_turns`) in front of the phone. During it
  a still phone camera sees the tags (metadata.json detections, 30 Hz) and the body estimator
  output is written (smpl_output/smpl_parameters.npz). `calibration_end_ns` marks its end;
- the whole take: nine IMU streams (imu/imu_data.csv, 100 Hz, PC arrival times batched every
  `read_period_ms`, random dropouts, one burst gap on one tracker after the calibration) and the
  glasses' MPS closed-loop trajectory at `mps_rate_hz` with T_device_cpf in
  device_calibration.json (Aria Gen 1 CAD value), or a given .vrs copied (its T_device_cpf used).

The motion is moved into a synthetic SLAM world first: a random yaw about Z and the translation
that puts the first CPF position at the origin (as Aria's SLAM world starts at the device), so
the floor sits about 1.6 m below the origin.

gt.npz (at the motion's frame rate, `GT_KEYS`; written atomically, nothing pickled):
timestamps_ns (T,) int64 UTC; joints_world (T, 22, 3) float32 m; T_world_root (T, 7) wxyz+xyz
(pelvis rotation and position); body_quats (T, 21, 4) wxyz local rotations of joints 1..21;
scored_joints (22,) bool; fps () float64; R_B_S (9, 3, 3) true mounts (bone ← sensor);
R_Wi_W (9, 3, 3) true IMU-world headings at t = 0 (IMU world ← SLAM world; the pelvis IMU world
Wp is tracker 1's); calibration_end_ns () int64; floor_z () float64 (physical floor, SLAM world);
metadata () JSON string: source, config (noise parameters, seed), heading drift rates
(R_Wi_W(t) = yaw(drift t) R_Wi_W), the burst gap, the camera pose, T_device_cpf, the skeleton
and the SLAM-from-source transform.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from roshi_engine import __version__
from roshi_engine.body.topology import NUM_JOINTS
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.evaluation.motion_source import (GroundTruthMotion, hold_in_place,
                                                   motion_from_bvh, motion_from_procedural,
                                                   prepend_calibration, transform_motion,
                                                   turn_around)
from roshi_engine.evaluation.synth_sensors import (body_estimates, head_trajectory,
                                                   imu_samples, still_camera, tag_detections,
                                                   tag_offsets_B, wearable_mounts)
from roshi_engine.geometry.so3 import matrix_to_quat, quat_to_matrix, yaw_quat
from roshi_engine.ingest.reference_writer import CameraSpec, smpl_arrays, write_reference_recording
from roshi_engine.link.profile import HardwareProfile, reference_profile
from roshi_engine.link.samples import SampleBatch
from roshi_engine.link.segments import SEGMENTS

__all__ = [
    "GT_NAME",
    "GT_KEYS",
    "GT_FORMAT",
    "MOTION_KINDS",
    "SynthConfig",
    "SynthTake",
    "SynthOutcome",
    "load_motion",
    "synthesize_take",
    "gt_arrays",
    "write_gt",
    "read_gt",
    "write_take_recording",
    "synthesize_session",
    "synthesize_recording",
    "run_synth",
]

GT_NAME = "gt.npz"
"""File name of the ground truth inside a synthetic session (or recording folder)."""
GT_KEYS: tuple[str, ...] = ("timestamps_ns", "joints_world", "T_world_root", "body_quats",
                            "scored_joints", "fps", "R_B_S", "R_Wi_W", "calibration_end_ns",
                            "floor_z", "metadata")
"""The arrays of gt.npz (module docstring)."""
GT_FORMAT = "roshi-synth-gt"
"""metadata["format"] of gt.npz."""
MOTION_KINDS = ("walk", "squat", "wave", "mixed")
"""Procedural motions (`link.motion.ProceduralMotion`)."""


@dataclass(frozen=True)
class SynthConfig:
    """Noise and layout of a synthetic take. Every noise magnitude (and the dropout, miss and
    gap amounts) is multiplied by `noise_scale`; `noise_scale=0` gives a clean take (the PC's
    read batching stays: it is how the reference protocol works)."""

    seed: int = 0
    """Seed of every random draw (mounts, headings, noise, camera, SLAM world)."""
    noise_scale: float = 1.0
    """Multiplier of all noise levels below."""
    imu_noise_deg: float = 0.5
    """RMS angle (deg) of the white noise on each IMU orientation (BNO085 class: ~0.5°)."""
    drift_deg_per_min: float = 0.5
    """Typical IMU heading drift (deg/min); per tracker × U(0.5, 1.5), random sign."""
    slam_noise_cm: float = 1.0
    """Per-axis std (cm) of the smooth SLAM position noise of the head trajectory."""
    slam_noise_deg: float = 0.3
    """RMS angle (deg) of the smooth SLAM rotation noise of the head trajectory."""
    tag_noise_deg: float = 2.0
    """RMS angle (deg) of the AprilTag pose noise (R_C_T)."""
    body_noise_deg: float = 5.0
    """RMS angle (deg) of the body estimator's noise on each bone rotation R_C_B."""
    tag_miss_rate: float = 0.1
    """Probability that a tag facing the camera is still not detected in a frame."""
    dropout_rate: float = 0.005
    """Fraction of IMU samples lost at random."""
    burst_gap_s: float = 0.5
    """Length (s) of one burst gap in one random tracker's stream (after the calibration)."""
    jitter_ms: float = 1.0
    """Std (ms) of each IMU sample's timing jitter around its 100 Hz slot."""
    read_period_ms: float = 20.0
    """The PC reads the dongle every this many ms; samples of one read share an arrival time."""
    latency_ms: float = 2.0
    """Dongle → PC latency (ms) added before the read batching."""
    calibration_s: float = 20.0
    """Length (s) of the calibration segment (phone video + body estimator)."""
    calibration_mode: Literal["prepend", "head"] = "prepend"
    """Mocap: "prepend" a segment made of the clip's first seconds (back and forth), or use the
    clip's "head" (its first `calibration_s`, at most half the clip). Procedural: always extra
    seconds (of squats) before the motion."""
    calibration_turns: float = 1.0
    """The subject turns round this many times during the calibration segment (every tag then
    faces the camera at some point; 0: no turn)."""
    camera_distance_m: float = 3.0
    """The phone camera stands this far beyond the pelvis's reach during the calibration."""
    video_fps: float = 30.0
    """Frame rate (Hz) of the calibration video."""
    mps_rate_hz: float = 200.0
    """Rate (Hz) of the written MPS trajectory. Aria MPS writes 1 kHz; 200 Hz is 5× faster to
    write and read and the importer resamples to 30 Hz anyway."""
    max_duration_s: float | None = None
    """Use at most this many seconds of a mocap clip (None: all)."""
    t0_utc_ns: int = 1_700_000_000_000_000_000
    """UTC of the take start (t = 0), ns."""

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not np.isfinite(v):
                raise RoshiError(f"must be finite, not {v}", field=f.name)
        if self.noise_scale < 0:
            raise RoshiError("must be >= 0", field="noise_scale")
        if self.calibration_s <= 0:
            raise RoshiError("must be > 0 (the calibration segment)", field="calibration_s")
        if self.calibration_mode not in ("prepend", "head"):
            raise RoshiError("must be prepend or head", field="calibration_mode")
        if self.video_fps <= 0 or self.mps_rate_hz <= 0 or self.read_period_ms <= 0:
            raise RoshiError("rates and the read period must be > 0", field="video_fps")

    def with_overrides(self, **kw: Any) -> SynthConfig:
        """A copy with the given fields replaced; None values are ignored (CLI defaults)."""
        return replace(self, **{k: v for k, v in kw.items() if v is not None})


@dataclass(frozen=True)
class SynthTake:
    """A synthetic take: the recorded streams and the truth behind them (module docstring)."""

    motion: GroundTruthMotion
    """The ground truth in the synthetic SLAM world (calibration segment included)."""
    config: SynthConfig
    imu: SampleBatch
    """IMU samples in CSV order (t_arrival_ns = PC arrival; t_utc_ns = true sample time)."""
    frames_t_utc_ns: np.ndarray
    """(F,) calibration video frame times (phone clock = UTC)."""
    detections: dict[str, np.ndarray]
    """Tag detections (`synth_sensors.tag_detections` columns)."""
    body: dict[str, np.ndarray]
    """Body estimator output (`synth_sensors.body_estimates` columns)."""
    trajectory_t_utc_ns: np.ndarray
    """(M,) MPS trajectory times."""
    T_world_device: np.ndarray
    """(M, 7) noisy MPS poses."""
    T_device_cpf: np.ndarray
    """(7,) the device calibration used."""
    R_B_S: np.ndarray
    """(9, 3, 3) true mounts, tracker order."""
    R_Wi_W: np.ndarray
    """(9, 3, 3) true IMU-world headings at t = 0."""
    drift_rad_per_s: np.ndarray
    """(9,) heading drift rates: R_Wi_W(t) = yaw(drift t) R_Wi_W."""
    calibration_end_ns: int
    """UTC ns at which the calibration segment ends."""
    camera: CameraSpec
    R_W_C: np.ndarray
    """(3, 3) the still phone camera (OpenCV frame) in the SLAM world."""
    p_W_C: np.ndarray
    """(3,) its position."""
    facts: dict[str, Any] = field(default_factory=dict)
    """JSON-able numbers: counts, the gap, the SLAM transform, the source."""

    @property
    def timestamps_ns(self) -> np.ndarray:
        """(T,) UTC ns of the ground-truth frames."""
        n = self.motion.num_frames
        return self.config.t0_utc_ns + np.round(np.arange(n) * 1e9 / self.motion.fps
                                                ).astype(np.int64)


@dataclass(frozen=True)
class SynthOutcome:
    """What `synthesize_session` / `synthesize_recording` wrote."""

    path: Path
    """The session (or recording) folder."""
    gt_path: Path
    """The gt.npz written."""
    layout: str
    """"session" or "roshi"."""
    facts: dict[str, Any]
    """Counts and times (as in gt.npz metadata)."""
    import_lines: tuple[str, ...] = ()
    """The importer's report lines (session layout)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (path, gt, layout and the facts)."""
        return {"path": str(self.path), "gt": str(self.gt_path), "layout": self.layout,
                **self.facts}

    def lines(self) -> list[str]:
        """Lines for the CLI."""
        f = self.facts
        out = [f"synthetic {self.layout} {self.path}: {f['source']}, {f['duration_s']:.1f} s "
               f"({f['num_frames']} frames at {f['fps']:g} fps), calibration segment "
               f"{f['calibration_s']:.1f} s",
               f"  IMU: {f['imu_samples']} samples from 9 trackers ({f['imu_dropped']} dropped, "
               f"gap {f['gap'].get('duration_s', 0):g} s on tracker "
               f"{f['gap'].get('tracker_id', '-')}); video: {f['video_frames']} frames, "
               f"{f['detections']} tag detections, {f['body_frames']} body-estimator frames; "
               f"head: {f['trajectory_poses']} MPS poses at {f['mps_rate_hz']:g} Hz",
               f"  ground truth: {self.gt_path}"]
        return out


# ---------------------------------------------------------------------------------------------
# motion


def load_motion(mocap: str | Path | None = None, motion_kind: str | None = None, *,
                duration_s: float | None = None, config: SynthConfig = SynthConfig(),
                height_m: float = 1.75, fps: float = 30.0) -> GroundTruthMotion:
    """The ground truth of a take, calibration segment included: a BVH clip (`mocap`) or a
    procedural motion (`motion_kind`, `duration_s` seconds, default 20, after a calibration
    segment of `config.calibration_s`). Raises `InputFileError` for a bad mocap path and
    `RoshiError` for a bad combination."""
    if (mocap is None) == (motion_kind is None):
        raise RoshiError("give a MOCAP file or --motion (one of them)", field="MOCAP")
    cal = config.calibration_s
    if motion_kind is not None:
        if motion_kind not in MOTION_KINDS:
            raise RoshiError(f"unknown motion {motion_kind!r}; one of {', '.join(MOTION_KINDS)}",
                             field="--motion")
        dur = 20.0 if duration_s is None else float(duration_s)
        if dur <= 0:
            raise RoshiError("must be > 0", field="--duration")
        m = motion_from_procedural(motion_kind, dur, seed=config.seed, height_m=height_m,
                                   fps=fps, calibration_s=cal)
    else:
        limit = duration_s if duration_s is not None else config.max_duration_s
        m = motion_from_bvh(mocap, max_duration_s=limit)  # type: ignore[arg-type]
        if config.calibration_mode == "prepend":
            m = prepend_calibration(m, cal)
        else:
            m = replace(m, calibration_frames=min(int(round(cal * m.fps)), m.num_frames // 2))
    m = hold_in_place(m, m.calibration_frames)
    return turn_around(m, m.calibration_frames, config.calibration_turns)


def _slam_world(rng: np.random.Generator, motion: GroundTruthMotion
                ) -> tuple[GroundTruthMotion, np.ndarray, np.ndarray]:
    """The motion in a synthetic SLAM world: random yaw, first CPF at the origin."""
    from roshi_engine.body.fk import cpf_pose  # (imports torch: lazily)
    R = quat_to_matrix(yaw_quat(rng.uniform(-np.pi, np.pi)))
    T_cpf0 = cpf_pose(motion.R_world_B[0], motion.joints_world[0], motion.skeleton.T_head_cpf)
    t = -R @ T_cpf0[4:]
    return transform_motion(motion, R, t), R, t


# ---------------------------------------------------------------------------------------------
# the take


def synthesize_take(motion: GroundTruthMotion, config: SynthConfig = SynthConfig(), *,
                    T_device_cpf: np.ndarray | None = None,
                    profile: HardwareProfile | None = None) -> SynthTake:
    """Everything the devices would record of `motion` (its first `calibration_frames` frames are
    the calibration segment; at least one frame is), in memory. `T_device_cpf` (7,) defaults to
    the Aria Gen 1 CAD value."""
    from roshi_engine.aria.vrs import GEN1_T_DEVICE_CPF
    if motion.num_frames < 2:
        raise RoshiError("the motion needs at least 2 frames", field="MOCAP")
    cfg = config
    s = float(cfg.noise_scale)
    profile = profile or reference_profile()
    rng = np.random.default_rng([int(cfg.seed), 0x53594E54])
    motion, R_slam_src, t_slam_src = _slam_world(rng, motion)
    n_cal = max(1, int(motion.calibration_frames))
    cal_end_s = n_cal / motion.fps
    t0 = int(cfg.t0_utc_ns)

    R_T_S = np.stack([profile.R_T_S(i + 1) for i in range(len(SEGMENTS))])
    R_B_T, R_B_S = wearable_mounts(rng, R_T_S)
    tag_B = tag_offsets_B(motion.skeleton.offsets_m, R_B_T)

    imu = imu_samples(
        rng, motion, R_B_S, tag_B, t0_utc_ns=t0, rate_hz=float(profile.rate_hz),
        noise_deg=cfg.imu_noise_deg * s, drift_deg_per_min=cfg.drift_deg_per_min * s,
        jitter_ms=cfg.jitter_ms * s, dropout_rate=min(1.0, cfg.dropout_rate * s),
        burst_gap_s=cfg.burst_gap_s * s, gap_after_s=cal_end_s,
        read_period_ms=cfg.read_period_ms, latency_ms=cfg.latency_ms, noise_scale=s)
    R_Wi_W = quat_to_matrix(yaw_quat(imu.psi0_rad))

    camera = CameraSpec(fps=float(cfg.video_fps))
    R_W_C, p_W_C = still_camera(motion, n_cal, cfg.camera_distance_m)
    frame_t = np.arange(0.0, cal_end_s, 1.0 / cfg.video_fps)
    det = tag_detections(rng, motion, frame_t, R_B_T, tag_B, R_W_C, p_W_C, camera,
                         noise_deg=cfg.tag_noise_deg * s, position_noise_m=0.005 * s,
                         miss_rate=min(1.0, cfg.tag_miss_rate * s))
    body = body_estimates(rng, motion, frame_t, R_W_C, p_W_C, noise_deg=cfg.body_noise_deg * s,
                          joint_noise_m=0.02 * s, miss_rate=min(1.0, 0.03 * s))

    T_dc = np.asarray(GEN1_T_DEVICE_CPF if T_device_cpf is None else T_device_cpf,
                      np.float64).reshape(7)
    t_traj, T_world_device, _ = head_trajectory(
        rng, motion, T_dc, rate_hz=cfg.mps_rate_hz, noise_m=cfg.slam_noise_cm * 0.01 * s,
        noise_deg=cfg.slam_noise_deg * s)

    facts = {
        "source": motion.source, "num_frames": motion.num_frames, "fps": motion.fps,
        "duration_s": round(motion.duration_s, 6), "calibration_frames": n_cal,
        "calibration_s": round(cal_end_s, 6), "imu_samples": len(imu.samples),
        "imu_dropped": imu.dropped, "gap": imu.gap, "video_frames": int(frame_t.size),
        "detections": int(det["tag_id"].size),
        "detections_per_tag": np.bincount(det["tag_id"], minlength=9).tolist(),
        "body_frames": int(body["frame_index"].size), "trajectory_poses": int(t_traj.size),
        "mps_rate_hz": cfg.mps_rate_hz,
        "R_slam_source": R_slam_src.tolist(), "t_slam_source": t_slam_src.tolist(),
    }
    return SynthTake(
        motion=motion, config=cfg, imu=imu.samples,
        frames_t_utc_ns=t0 + np.round(frame_t * 1e9).astype(np.int64), detections=det,
        body=body, trajectory_t_utc_ns=t0 + np.round(t_traj * 1e9).astype(np.int64),
        T_world_device=T_world_device, T_device_cpf=T_dc, R_B_S=R_B_S, R_Wi_W=R_Wi_W,
        drift_rad_per_s=imu.drift_rad_per_s, calibration_end_ns=t0 + int(round(cal_end_s * 1e9)),
        camera=camera, R_W_C=R_W_C, p_W_C=p_W_C, facts=facts)


# ---------------------------------------------------------------------------------------------
# ground truth file


def gt_arrays(take: SynthTake) -> dict[str, np.ndarray]:
    """The arrays of gt.npz for `take` (module docstring; keys `GT_KEYS`)."""
    from roshi_engine.body.fk import global_to_local  # (imports torch: lazily)
    m, cfg = take.motion, take.config
    R_root, R_local = global_to_local(m.R_world_B)
    meta = {
        "format": GT_FORMAT, "format_version": 1, "roshi_version": __version__,
        "source": m.source, "seed": int(cfg.seed), "config": asdict(cfg),
        "t0_utc_ns": int(cfg.t0_utc_ns),
        "heading_drift_rad_per_s": take.drift_rad_per_s.tolist(),
        "heading_drift_deg_per_min": np.rad2deg(take.drift_rad_per_s * 60.0).tolist(),
        "camera": {"R_W_C": take.R_W_C.tolist(), "p_W_C": take.p_W_C.tolist(),
                   "K": [list(r) for r in take.camera.K]},
        "T_device_cpf": take.T_device_cpf.tolist(), "skeleton": m.skeleton.to_dict(),
        "frames": "R_Wi_W(t) = yaw(heading_drift_rad_per_s * t) R_Wi_W, t s from t0_utc_ns; "
                  "IMU quaternion R_Wi_S = R_Wi_W(t) R_W_B R_B_S",
        "facts": take.facts,
    }
    return {
        "timestamps_ns": take.timestamps_ns,
        "joints_world": m.joints_world.astype(np.float32),
        "T_world_root": np.concatenate([matrix_to_quat(R_root), m.joints_world[:, 0]], axis=1),
        "body_quats": matrix_to_quat(R_local),
        "scored_joints": np.asarray(m.scored_joints, bool).reshape(NUM_JOINTS),
        "fps": np.asarray(float(m.fps)),
        "R_B_S": take.R_B_S.copy(),
        "R_Wi_W": take.R_Wi_W.copy(),
        "calibration_end_ns": np.asarray(int(take.calibration_end_ns), np.int64),
        "floor_z": np.asarray(float(m.floor_z)),
        "metadata": np.asarray(json.dumps(meta)),
    }


def write_gt(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """Write gt.npz atomically (a temporary name, then rename)."""
    import os
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, p)
    return p


def read_gt(path: str | Path) -> dict[str, Any]:
    """A gt.npz, validated: the arrays (`GT_KEYS`) with 0-d ones as Python scalars and
    "metadata" parsed; raises `InputFileError` for a missing file or key, or a bad shape."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            d = {k: np.asarray(z[k]) for k in z.files}
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not a readable gt.npz ({e})", path=p) from None
    for k in GT_KEYS:
        if k not in d:
            raise InputFileError("missing array", path=p, field=k)
    T = d["timestamps_ns"].shape[0]
    shapes = {"joints_world": (T, 22, 3), "T_world_root": (T, 7), "body_quats": (T, 21, 4),
              "scored_joints": (22,), "R_B_S": (9, 3, 3), "R_Wi_W": (9, 3, 3)}
    for k, shp in shapes.items():
        if d[k].shape != shp:
            raise InputFileError(f"has shape {d[k].shape}, expected {shp}", path=p, field=k)
    out: dict[str, Any] = dict(d)
    out["fps"] = float(d["fps"])
    out["calibration_end_ns"] = int(d["calibration_end_ns"])
    out["floor_z"] = float(d["floor_z"])
    out["metadata"] = json.loads(str(d["metadata"]))
    return out


# ---------------------------------------------------------------------------------------------
# files


def write_take_recording(take: SynthTake, out_dir: str | Path, *,
                         vrs: str | Path | None = None, write_gt_file: bool = True) -> Path:
    """Write `take` as a RoSHI reference recording into `out_dir` (and `out_dir/gt.npz` unless
    `write_gt_file` is False; the importer lists it as not part of the layout). With `vrs`, that
    .vrs is copied instead of writing device_calibration.json (the take must have been made with
    its T_device_cpf)."""
    smpl = smpl_arrays(frame_index=take.body["frame_index"],
                       joint_rotations=take.body["joint_rotations"], joints=take.body["joints"],
                       cam_t=take.body["cam_t"])
    out = write_reference_recording(
        out_dir, imu=take.imu, frames={"t_utc_ns": take.frames_t_utc_ns},
        detections=take.detections, camera=take.camera, smpl=smpl,
        trajectory={"t_utc_ns": take.trajectory_t_utc_ns, "T_world_device": take.T_world_device},
        device_calibration_json=None if vrs is not None else take.T_device_cpf,
        vrs_copy_from=vrs, name=None if vrs is not None else "synthetic")
    if write_gt_file:
        write_gt(out / GT_NAME, gt_arrays(take))
    return out


def _vrs_T_device_cpf(vrs: str | Path | None) -> np.ndarray | None:
    if vrs is None:
        return None
    p = Path(vrs)
    if not p.is_file():
        raise InputFileError("no such .vrs file", path=p)
    from roshi_engine.ingest.roshi_reference import read_vrs_device_calibration
    return read_vrs_device_calibration(p).T_device_cpf


def _check_target(path: Path, what: str) -> None:
    if path.exists() and (not path.is_dir() or any(path.iterdir())):
        raise InputFileError(f"exists and is not an empty folder; give a new {what} folder",
                             path=path)


def synthesize_recording(motion: GroundTruthMotion, out_dir: str | Path,
                         config: SynthConfig = SynthConfig(), *,
                         vrs: str | Path | None = None) -> SynthOutcome:
    """`roshi synth --layout roshi`: a RoSHI reference recording folder (new or empty) with the
    take and `gt.npz`."""
    out = Path(out_dir)
    _check_target(out, "recording")
    take = synthesize_take(motion, config, T_device_cpf=_vrs_T_device_cpf(vrs))
    write_take_recording(take, out, vrs=vrs)
    return SynthOutcome(path=out, gt_path=out / GT_NAME, layout="roshi", facts=take.facts)


def synthesize_session(motion: GroundTruthMotion, session_dir: str | Path,
                       config: SynthConfig = SynthConfig(), *,
                       vrs: str | Path | None = None) -> SynthOutcome:
    """`roshi synth --session S`: the take written as a reference recording in a temporary folder
    beside S, imported into the NEW session S (`import_roshi_recording`; the temporary folder is
    removed), and `S/gt.npz`."""
    from roshi_engine.ingest.roshi_import import import_roshi_recording
    session = Path(session_dir)
    _check_target(session, "session")
    take = synthesize_take(motion, config, T_device_cpf=_vrs_T_device_cpf(vrs))
    session.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{session.name}.synth-", dir=session.parent))
    try:
        rec = write_take_recording(take, tmp / "recording", vrs=vrs, write_gt_file=False)
        report = import_roshi_recording(rec, session)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    gt = write_gt(session / GT_NAME, gt_arrays(take))
    return SynthOutcome(path=session, gt_path=gt, layout="session", facts=take.facts,
                        import_lines=tuple(report.lines()))


def run_synth(*, mocap: str | Path | None = None, motion_kind: str | None = None,
              duration_s: float | None = None, layout: str = "session",
              session: str | Path | None = None, out: str | Path | None = None,
              vrs: str | Path | None = None, height_m: float | None = None,
              config: SynthConfig = SynthConfig()) -> SynthOutcome:
    """`roshi synth`: the motion (`load_motion`), then a session (`layout="session"`, needs
    `session`) or a RoSHI reference recording (`layout="roshi"`, needs `out`). Raises
    `RoshiError` / `InputFileError` (one line) for bad arguments or files."""
    if layout == "session":
        if session is None or out is not None:
            raise RoshiError("--layout session writes a session: give --session DIR (not --out)",
                             field="--session")
    elif layout == "roshi":
        if out is None or session is not None:
            raise RoshiError("--layout roshi writes a recording folder: give --out DIR (not "
                             "--session)", field="--out")
    else:
        raise RoshiError(f"unknown layout {layout!r}; session or roshi", field="--layout")
    if height_m is not None and not 0.5 < height_m < 2.6:
        raise RoshiError(f"{height_m} m is not a human height", field="--height")
    target = Path(session if layout == "session" else out)  # type: ignore[arg-type]
    _check_target(target, layout if layout == "session" else "recording")
    motion = load_motion(mocap, motion_kind, duration_s=duration_s, config=config,
                         height_m=1.75 if height_m is None else float(height_m))
    if layout == "session":
        return synthesize_session(motion, target, config, vrs=vrs)
    return synthesize_recording(motion, target, config, vrs=vrs)
