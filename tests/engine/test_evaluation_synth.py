"""Synthetic sessions (`roshi synth`): ground truth, frames of every stream, calibration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from roshi_engine.body import topology as smpl
from roshi_engine.body.fk import cpf_pose, local_to_global
from roshi_engine.calibration.session_calibration import calibrate_session
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.evaluation.motion_source import (motion_from_bvh, motion_from_procedural,
                                                   prepend_calibration,
                                                   procedural_bone_rotations, turn_around)
from roshi_engine.evaluation.synth import (GT_KEYS, SynthConfig, gt_arrays, load_motion,
                                           read_gt, synthesize_recording, synthesize_session,
                                           synthesize_take)
from roshi_engine.evaluation.synth_sensors import SEGMENT_JOINTS, sample_rotations
from roshi_engine.geometry.so3 import (geodesic_distance, geodesic_distance_matrix,
                                       matrix_to_quat, quat_to_matrix, yaw_quat)
from roshi_engine.ingest.roshi_import import import_roshi_recording
from roshi_engine.link.motion import ProceduralMotion
from roshi_engine.link.segments import SEGMENTS
from roshi_engine.session import open_session

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
CLIP = DATA / "motion" / "bandai-namco" / "dataset-2" / "dataset-2_walk_normal_003.bvh"
VRS = DATA / "aria" / "vrs" / "aria_everyday_activities_recording.vrs"
needs_clip = pytest.mark.skipif(not CLIP.is_file(), reason="Bandai Namco BVH clips missing")

# Short takes: 8 s calibration segment (one turn) + 4 s of the clip.
CFG = SynthConfig(seed=3, calibration_s=8.0, max_duration_s=4.0)


def _gt_bones(gt: dict) -> np.ndarray:
    """(T, 22, 3, 3) global bone rotations from gt.npz's root and local quaternions."""
    return local_to_global(quat_to_matrix(gt["T_world_root"][:, :4]),
                           quat_to_matrix(gt["body_quats"]))


def _imu_bone_errors_deg(t_rel_s: np.ndarray, tracker_id: np.ndarray, quat_wxyz: np.ndarray,
                         gt: dict, R_B_S: np.ndarray) -> np.ndarray:
    """Angle between R_Wi_W(t)^T R_Wi_S(t) R_B_S^T and the GT bone, per sample (deg)."""
    R_W_B = matrix_to_quat(_gt_bones(gt))
    drift = np.asarray(gt["metadata"]["heading_drift_rad_per_s"])
    out = np.full(t_rel_s.shape, np.nan)
    for i in range(9):
        m = tracker_id == i + 1
        q_true, _ = sample_rotations(R_W_B[:, SEGMENT_JOINTS[i]], gt["fps"], t_rel_s[m])
        R_Wi_W = quat_to_matrix(yaw_quat(drift[i] * t_rel_s[m])) @ gt["R_Wi_W"][i]
        R_est = np.swapaxes(R_Wi_W, -1, -2) @ quat_to_matrix(quat_wxyz[m]) @ R_B_S[i].T
        out[m] = np.degrees(geodesic_distance_matrix(R_est, quat_to_matrix(q_true)))
    return out


@pytest.fixture(scope="module")
def mocap_session(tmp_path_factory) -> dict:
    if not CLIP.is_file():
        pytest.skip("Bandai Namco BVH clips missing")
    S = tmp_path_factory.mktemp("synth") / "session"
    motion = load_motion(CLIP, config=CFG)
    out = synthesize_session(motion, S, CFG)
    return {"session": S, "outcome": out, "gt": read_gt(S / "gt.npz"), "motion": motion}


# ---------------------------------------------------------------------------------------------
# gt.npz


@needs_clip
def test_gt_keys_shapes_and_times(mocap_session):
    S, gt = mocap_session["session"], mocap_session["gt"]
    with np.load(S / "gt.npz", allow_pickle=False) as z:
        assert sorted(z.files) == sorted(GT_KEYS)
        assert z["joints_world"].dtype == np.float32 and z["timestamps_ns"].dtype == np.int64
        assert z["scored_joints"].dtype == bool and z["metadata"].shape == ()
    src = motion_from_bvh(CLIP, max_duration_s=4.0)
    n_cal = int(round(8.0 * src.fps))
    T = n_cal + src.num_frames
    assert gt["fps"] == src.fps == 30.0
    assert gt["joints_world"].shape == (T, 22, 3) and gt["body_quats"].shape == (T, 21, 4)
    assert gt["T_world_root"].shape == (T, 7)
    assert gt["R_B_S"].shape == gt["R_Wi_W"].shape == (9, 3, 3)
    t0 = gt["metadata"]["t0_utc_ns"]
    np.testing.assert_array_equal(gt["timestamps_ns"],
                                  t0 + np.round(np.arange(T) * 1e9 / 30).astype(np.int64))
    assert gt["calibration_end_ns"] == gt["timestamps_ns"][n_cal]
    # the synthesized joint of the rig (spine3) is not scored; the rest is
    assert gt["scored_joints"].tolist() == [n not in ("spine3",) for n in smpl.JOINT_NAMES]
    # the root pose is the pelvis joint; rotations are proper, mounts orthonormal
    np.testing.assert_allclose(gt["T_world_root"][:, 4:], gt["joints_world"][:, 0], atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(gt["body_quats"], axis=-1), 1.0, atol=1e-9)
    for R in (gt["R_B_S"], gt["R_Wi_W"]):
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape),
                                   atol=1e-9)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_allclose(gt["R_Wi_W"][:, 2], [[0, 0, 1]] * 9, atol=1e-12)  # yaw only
    # the clip part is the mocap itself, moved rigidly (yaw + translation) into the SLAM world
    J_src = src.joints_world
    J_gt = gt["joints_world"][n_cal:].astype(np.float64)
    R = np.asarray(gt["metadata"]["facts"]["R_slam_source"])
    t = np.asarray(gt["metadata"]["facts"]["t_slam_source"])
    np.testing.assert_allclose(J_gt, J_src @ R.T + t, atol=1e-4)
    assert gt["floor_z"] == pytest.approx(src.floor_z + t[2])
    assert gt["floor_z"] < -1.2  # the SLAM origin is at the first CPF position, floor below
    # the ground truth's lowest foot joints sit a few cm above the floor
    feet = gt["joints_world"][n_cal:, [7, 8, 10, 11], 2].min(axis=1) - gt["floor_z"]
    assert 0.0 < np.percentile(feet, 5) < 0.08
    meta = gt["metadata"]
    assert meta["source"].startswith("bvh:") and meta["config"]["seed"] == 3
    assert len(meta["heading_drift_deg_per_min"]) == 9


@needs_clip
def test_session_layout(mocap_session):
    S = mocap_session["session"]
    s = open_session(S)
    assert s.state == "closed"
    imp = S / "imports" / "roshi_reference"
    for name in ("detections.arrow", "body_estimator.npz", "head_trajectory.arrow",
                 "device_calibration.json", "camera.json", "imu_data.csv"):
        assert (imp / name).is_file(), name
    assert not any(p.name.startswith(".session.synth-") for p in S.parent.iterdir())
    facts = mocap_session["outcome"].facts
    assert facts["gap"]["duration_s"] == 0.5 and facts["imu_dropped"] > 0
    ids, counts = np.unique(s.samples().tracker_id, return_counts=True)
    assert ids.tolist() == list(range(1, 10))
    gap_tracker = facts["gap"]["tracker_id"]
    # the tracker with the burst gap lost about 50 more samples than the others
    assert counts[gap_tracker - 1] < np.median(counts) - 30


# ---------------------------------------------------------------------------------------------
# frames


def test_clean_take_imu_matches_the_frame_formula():
    """noise_scale=0, true sample times: R_Wi_S = R_Wi_W(t) R_W_B(t) R_B_S exactly."""
    cfg = SynthConfig(seed=1, noise_scale=0.0, drift_deg_per_min=0.5, calibration_s=3.0)
    take = synthesize_take(load_motion(motion_kind="wave", duration_s=2.0, config=cfg), cfg)
    assert take.facts["imu_dropped"] == 0 and take.facts["gap"] == {}
    gt = read_gt_from(take)
    t = (take.imu.t_utc_ns - cfg.t0_utc_ns) / 1e9
    e = _imu_bone_errors_deg(t, take.imu.tracker_id, take.imu.quat_wxyz, gt, take.R_B_S)
    assert np.nanmax(e) < 1e-3
    # a wrong mount (another tracker's) is far off: the check can fail
    wrong = _imu_bone_errors_deg(t, take.imu.tracker_id, take.imu.quat_wxyz, gt,
                                 np.roll(take.R_B_S, 1, axis=0))
    assert np.median(wrong) > 20.0
    # the tag detections face the camera: outward normal (-z of the tag) toward it
    R_C_T, p = take.detections["R_C_T"], take.detections["position"]
    normal_C = -R_C_T[:, :, 2]
    assert np.all(np.einsum("di,di->d", normal_C, -p) > 0)
    # and are the mount seen from the camera: R_B_S = R_C_B^T R_C_T R_T_S per detection
    R_W_B = _gt_bones(gt)
    f = take.detections["frame_index"]
    k = take.detections["tag_id"]
    frame_t = (take.frames_t_utc_ns - cfg.t0_utc_ns) / 1e9
    assert np.allclose(frame_t * gt["fps"], np.round(frame_t * gt["fps"]))  # on GT frames here
    R_C_B = take.R_W_C.T @ R_W_B[np.round(frame_t[f] * gt["fps"]).astype(int),
                                 np.asarray(SEGMENT_JOINTS)[k]]
    from roshi_engine.link.profile import reference_profile
    R_T_S = reference_profile().R_T_S(1)
    est = np.swapaxes(R_C_B, -1, -2) @ R_C_T @ R_T_S
    assert np.degrees(geodesic_distance_matrix(est, take.R_B_S[k])).max() < 1e-4


def read_gt_from(take) -> dict:
    arrays = gt_arrays(take)
    out = dict(arrays)
    out["fps"] = float(arrays["fps"])
    out["metadata"] = json.loads(str(arrays["metadata"]))
    return out


@needs_clip
def test_true_calibration_reproduces_gt_bones_from_session_samples(mocap_session):
    """The imported (de-batched) samples with the TRUE mounts and headings give the GT bones
    within the injected noise (0.5° RMS) plus the reference protocol's timing error."""
    S, gt = mocap_session["session"], mocap_session["gt"]
    sm = open_session(S).samples()
    t = (sm.t_utc_ns - gt["metadata"]["t0_utc_ns"]) / 1e9
    e = _imu_bone_errors_deg(t, sm.tracker_id, sm.quat_wxyz, gt, gt["R_B_S"])
    assert np.median(e) < 1.5 and np.percentile(e, 95) < 5.0
    # the headings matter: without R_Wi_W the bones are far off
    gt_no_heading = dict(gt, R_Wi_W=np.broadcast_to(np.eye(3), (9, 3, 3)))
    e_bad = _imu_bone_errors_deg(t, sm.tracker_id, sm.quat_wxyz, gt_no_heading, gt["R_B_S"])
    assert np.median(e_bad) > 10.0


@needs_clip
def test_calibrate_recovers_the_true_mounts_and_headings(mocap_session):
    S, gt = mocap_session["session"], mocap_session["gt"]
    out = calibrate_session(S)
    assert out.method == "vision" and out.status == "pass", "\n".join(out.lines())
    for tid, tc in out.result.trackers.items():
        e = np.degrees(geodesic_distance_matrix(tc.R_B_S, gt["R_B_S"][tid - 1]))
        assert e < 3.0, (SEGMENTS[tid - 1], e)
        R_Wp_Wi = gt["R_Wi_W"][0] @ gt["R_Wi_W"][tid - 1].T  # Wp = tracker 1's IMU world
        eh = np.degrees(geodesic_distance_matrix(tc.R_Wp_Wi_heading, R_Wp_Wi))
        assert eh < 3.0, (SEGMENTS[tid - 1], eh)


@needs_clip
def test_head_trajectory_is_the_gt_cpf(mocap_session):
    S, gt = mocap_session["session"], mocap_session["gt"]
    with pa.memory_map(str(S / "imports" / "roshi_reference" / "head_trajectory.arrow")) as f:
        head = pa.ipc.open_file(f).read_all()
    t = head.column("t_utc_ns").to_numpy()
    T = np.stack([head.column(c).to_numpy() for c in ("qw", "qx", "qy", "qz", "tx", "ty", "tz")],
                 axis=1)
    assert head.column("valid").to_numpy(zero_copy_only=False).all()
    T_head_cpf = np.asarray(gt["metadata"]["skeleton"]["T_head_cpf"])
    want = cpf_pose(_gt_bones(gt), gt["joints_world"].astype(np.float64), T_head_cpf)
    k = np.searchsorted(gt["timestamps_ns"], t).clip(0, len(want) - 1)
    close = np.abs(gt["timestamps_ns"][k] - t) < 2_000_000
    assert close.mean() > 0.9
    d = np.linalg.norm(T[close, 4:] - want[k[close], 4:], axis=1)
    a = np.degrees(geodesic_distance(T[close, :4], want[k[close], :4]))
    assert np.median(d) < 0.03 and d.max() < 0.08  # 1 cm per-axis SLAM noise
    assert np.median(a) < 1.0 and a.max() < 3.0  # 0.3° SLAM noise


# ---------------------------------------------------------------------------------------------
# procedural motion


def test_procedural_mapping_and_planted_feet():
    m = motion_from_procedural("walk", 4.0, seed=2, height_m=1.8)
    pm = ProceduralMotion("walk", seed=2, height_m=1.8)
    bones = pm.bone_matrices(np.arange(m.num_frames) / m.fps)
    for seg, j in smpl.SEGMENT_TO_JOINT.items():
        np.testing.assert_allclose(m.R_world_B[:, j], bones[seg], atol=1e-12)
    R = procedural_bone_rotations(bones)
    assert geodesic_distance_matrix(R[:, smpl.SPINE3], bones["chest"]).max() < 1e-12
    # spine1/spine2 lie between pelvis and chest
    d_pc = geodesic_distance_matrix(bones["pelvis"], bones["chest"])
    np.testing.assert_allclose(geodesic_distance_matrix(bones["pelvis"], R[:, smpl.SPINE1]),
                               d_pc / 3, atol=1e-9)
    J = m.joints_world
    assert np.all(np.isfinite(J)) and m.scored_joints.all() and m.floor_z == 0.0
    # the lowest sole touches the floor in every frame: toe joints a few cm above it
    lowest = J[:, [7, 8, 10, 11], 2].min(axis=1)
    assert 0.0 < lowest.min() and lowest.max() < 0.09
    # it walks (~1 m/s) and the lowest foot joint hardly slides while planted
    speed = np.linalg.norm(np.diff(J[:, 0, :2], axis=0), axis=1).sum() / m.duration_s
    assert speed > 0.6
    toes = J[:, [10, 11]]
    planted = (toes[1:, :, 2] < 0.035) & (toes[:-1, :, 2] < 0.035)
    slide = np.linalg.norm(np.diff(toes[..., :2], axis=0), axis=-1) * m.fps
    assert planted.sum() > 30 and np.median(slide[planted]) < 0.1  # walking speed: > 0.6
    # bone lengths are the skeleton's
    d = np.linalg.norm(J[:, 1:] - J[:, list(smpl.PARENTS[1:])], axis=-1)
    np.testing.assert_allclose(d, np.broadcast_to(m.skeleton.bone_lengths, d.shape), atol=1e-9)


def test_procedural_session_calibrates(tmp_path):
    cfg = SynthConfig(seed=0, calibration_s=8.0)
    motion = load_motion(motion_kind="squat", duration_s=2.0, config=cfg)
    assert motion.calibration_frames == 240 and motion.num_frames == 240 + 61
    synthesize_session(motion, tmp_path / "s", cfg)
    gt = read_gt(tmp_path / "s" / "gt.npz")
    assert gt["metadata"]["source"] == "procedural:squat" and gt["scored_joints"].all()
    out = calibrate_session(tmp_path / "s")
    e = [np.degrees(geodesic_distance_matrix(tc.R_B_S, gt["R_B_S"][tid - 1]))
         for tid, tc in out.result.trackers.items()]
    assert out.status != "fail" and max(e) < 3.0


# ---------------------------------------------------------------------------------------------
# recording layout, options, errors


def test_layout_roshi_imports(tmp_path):
    cfg = SynthConfig(seed=5, calibration_s=4.0, mps_rate_hz=1000.0)
    motion = load_motion(motion_kind="wave", duration_s=1.0, config=cfg)
    out = synthesize_recording(motion, tmp_path / "rec", cfg)
    rec = out.path
    assert (rec / "imu" / "imu_data.csv").is_file() and (rec / "metadata.json").is_file()
    assert (rec / "smpl_output" / "smpl_parameters.npz").is_file()
    assert (rec / "device_calibration.json").is_file() and (rec / "gt.npz").is_file()
    traj = rec / "mps_synthetic_vrs" / "slam" / "closed_loop_trajectory.csv"
    assert sum(1 for _ in traj.open()) - 1 == int(5.0 * 1000) + 1  # 1 kHz over the take
    rep = import_roshi_recording(rec, tmp_path / "s")
    assert "imports/roshi_reference/head_trajectory.arrow" in rep.written
    assert any("gt.npz" in w for w in rep.warnings)  # not part of the layout: listed, ignored
    doc = json.loads((rec / "metadata.json").read_text())
    assert doc["calibrationSegment"]["allRequiredTagsSeen"] is True
    assert len(doc["frames"]) == 120


@pytest.mark.skipif(not VRS.is_file(), reason="sample VRS missing")
def test_vrs_is_copied_and_its_calibration_used(tmp_path):
    from roshi_engine.ingest.roshi_reference import read_vrs_device_calibration
    cfg = SynthConfig(seed=1, calibration_s=3.0, noise_scale=0.0)
    motion = load_motion(motion_kind="squat", duration_s=1.0, config=cfg)
    out = synthesize_session(motion, tmp_path / "s", cfg, vrs=VRS)
    cal = json.loads((out.path / "imports" / "roshi_reference" /
                      "device_calibration.json").read_text())
    assert cal["source"].startswith("vrs:")
    T_dc = read_vrs_device_calibration(VRS).T_device_cpf
    np.testing.assert_allclose(read_gt(out.gt_path)["metadata"]["T_device_cpf"], T_dc)


def test_determinism_and_seed():
    cfg = SynthConfig(seed=4, calibration_s=2.0)
    m = load_motion(motion_kind="walk", duration_s=1.0, config=cfg)
    a, b = synthesize_take(m, cfg), synthesize_take(m, cfg)
    np.testing.assert_array_equal(a.imu.quat_wxyz, b.imu.quat_wxyz)
    np.testing.assert_array_equal(a.R_B_S, b.R_B_S)
    c = synthesize_take(m, cfg.with_overrides(seed=5))
    assert not np.allclose(a.R_B_S, c.R_B_S)


def test_calibration_segment_helpers():
    m = motion_from_procedural("wave", 2.0, seed=0)
    p = prepend_calibration(m, 1.0)
    assert p.calibration_frames == 30 and p.num_frames == m.num_frames + 30
    np.testing.assert_array_equal(p.joints_world[29], m.joints_world[1])  # ..., 1, then 0
    np.testing.assert_array_equal(p.joints_world[30:], m.joints_world)
    t = turn_around(p, 30, 1.0)
    np.testing.assert_allclose(t.joints_world[0], p.joints_world[0], atol=1e-12)  # whole turn
    np.testing.assert_array_equal(t.joints_world[30:], p.joints_world[30:])
    heading = [np.arctan2(*t.R_world_B[k, 0][[1, 0], 2]) for k in range(31)]
    assert np.ptp(np.unwrap(heading)) > 5.0  # turned round (~2π)
    head_mode = load_motion(CLIP, config=SynthConfig(calibration_mode="head",
                                                     calibration_s=2.0)) \
        if CLIP.is_file() else None
    if head_mode is not None:
        src = motion_from_bvh(CLIP)
        assert head_mode.num_frames == src.num_frames and head_mode.calibration_frames == 60


def test_errors_are_one_line(tmp_path):
    with pytest.raises(InputFileError) as e:
        load_motion(tmp_path / "nope.bvh")
    assert "nope.bvh" in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(RoshiError):
        load_motion()
    with pytest.raises(RoshiError):
        load_motion(tmp_path / "x.bvh", "walk")
    with pytest.raises(RoshiError):
        load_motion(motion_kind="jump")
    with pytest.raises(RoshiError):
        SynthConfig(noise_scale=-1.0)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "f").write_text("x")
    cfg = SynthConfig(calibration_s=1.0)
    with pytest.raises(InputFileError):
        synthesize_session(load_motion(motion_kind="walk", duration_s=0.5, config=cfg), busy, cfg)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["busy"]  # nothing left behind


@needs_clip
def test_oracle_imu_only_reconstruction_reaches_the_injected_noise(mocap_session):
    """IMU-only bones with the TRUE calibration (tracked joints from the session's samples, the rest
    from the ground truth), joints by FK on the ground truth's skeleton: JAE near the injected
    orientation noise (0.5° RMS), far from what the uncalibrated samples give."""
    from roshi_engine.body.fk import fk_numpy, global_to_local
    from roshi_engine.body.skeleton import Skeleton
    from roshi_engine.evaluation.metrics import jae_deg, mpjpe_cm
    S, gt = mocap_session["session"], mocap_session["gt"]
    sm = open_session(S).samples()
    t0 = gt["metadata"]["t0_utc_ns"]
    t_s = (sm.t_utc_ns - t0) / 1e9
    t_gt = (gt["timestamps_ns"] - t0) / 1e9
    scored_t = gt["timestamps_ns"] >= gt["calibration_end_ns"]
    drift = np.asarray(gt["metadata"]["heading_drift_rad_per_s"])
    sk = Skeleton.from_dict(gt["metadata"]["skeleton"])

    def reconstruct(R_B_S: np.ndarray, R_Wi_W: np.ndarray) -> np.ndarray:
        R = _gt_bones(gt).copy()
        for i in range(9):
            m = sm.tracker_id == i + 1
            k = np.clip(np.searchsorted(t_s[m], t_gt), 0, m.sum() - 1)  # nearest later sample
            Ri = quat_to_matrix(sm.quat_wxyz[m][k])
            R_Wi_W_t = quat_to_matrix(yaw_quat(drift[i] * t_gt)) @ R_Wi_W[i]
            R[:, SEGMENT_JOINTS[i]] = np.swapaxes(R_Wi_W_t, -1, -2) @ Ri @ R_B_S[i].T
        root, loc = global_to_local(R)
        J, _ = fk_numpy(root, gt["joints_world"][:, 0], loc, sk.offsets_m)
        return J

    J_ok = reconstruct(gt["R_B_S"], gt["R_Wi_W"])
    mask = gt["scored_joints"]
    jae = jae_deg(J_ok[scored_t], gt["joints_world"][scored_t], mask)
    assert 0.0 < jae < 3.0, jae
    assert mpjpe_cm(J_ok[scored_t], gt["joints_world"][scored_t], mask) < 3.0
    eye = np.broadcast_to(np.eye(3), (9, 3, 3))
    J_bad = reconstruct(eye, eye)
    assert jae_deg(J_bad[scored_t], gt["joints_world"][scored_t], mask) > 3 * jae + 5.0
