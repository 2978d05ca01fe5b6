"""Pose inputs (`pose.inputs`): calibration per sample, grid resampling, the world yaw, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from _pose_synth import T0, replace_head_valid, rz, write_synth_session
from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import quat_to_matrix, random_quat, rotvec_to_quat
from roshi_engine.pose.inputs import (SEGMENT_JOINTS, estimate_world_yaw, load_pose_inputs,
                                      resample_bone_quats)


def bone_error(inp, take) -> np.ndarray:
    """(T, 9) max abs matrix difference to the true bones (NaN where invalid)."""
    idx = np.searchsorted(take.t_head_ns, inp.t_ns)
    assert np.array_equal(take.t_head_ns[idx], inp.t_ns)
    truth = take.R_world_B[idx][:, list(SEGMENT_JOINTS)]
    return np.abs(inp.R_world_B - truth).max(axis=(-1, -2))


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    return write_synth_session(tmp_path_factory.mktemp("p") / "s", tilt=True)


def test_exact_inputs_reproduce_true_bones(plain) -> None:
    inp = load_pose_inputs(plain.path)
    assert np.array_equal(inp.t_ns, plain.t_head_ns)  # IMU covers the whole head grid
    assert inp.bone_valid.all() and inp.head_valid.all()
    assert np.nanmax(bone_error(inp, plain)) < 1e-9
    yaw = np.degrees(np.arctan2(inp.R_world_Wp[1, 0], inp.R_world_Wp[0, 0]))
    assert yaw == pytest.approx(35.0, abs=1e-6)
    assert inp.info["heading"]["inlier_fraction"] == 1.0
    assert np.allclose(inp.R_world_Wp, rz(np.deg2rad(35.0)), atol=1e-9)
    assert inp.floor_z == pytest.approx(-1.2)
    assert inp.info["floor"]["source"].endswith("floor.json")
    assert inp.versions_used() == [1] and (inp.calibration_versions == 1).all()
    assert np.allclose(inp.T_world_cpf, plain.T_world_cpf)
    assert inp.rate_hz == pytest.approx(30.0, rel=1e-4)
    assert inp.skeleton.source == "default"


def test_digest_stable_and_sensitive(plain, tmp_path) -> None:
    a = load_pose_inputs(plain.path)
    b = load_pose_inputs(plain.path)
    assert a.input_digest() == b.input_digest()
    other = write_synth_session(tmp_path / "o", tilt=True, seed=1)  # other mounts, same motion
    c = load_pose_inputs(other.path)
    assert np.nanmax(bone_error(c, other)) < 1e-9
    # same bones (exact calibration), but different skeleton -> different digest
    from roshi_engine.body.skeleton import default_skeleton
    d = load_pose_inputs(plain.path, skeleton=default_skeleton(1.6))
    assert d.input_digest() != a.input_digest()


def test_calibration_version_in_force_per_sample(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", slip_at_s=3.0)
    inp = load_pose_inputs(take.path)
    assert inp.versions_used() == [1, 2]
    t_s = (inp.t_ns - T0) / 1e9
    assert (inp.calibration_versions[t_s < 3.0] == 1).all()
    assert (inp.calibration_versions[t_s >= 3.0] == 2).all()
    # each sample is calibrated with its own version: exact on both sides of the switch
    assert np.nanmax(bone_error(inp, take)) < 1e-9


def test_imu_rate_off_the_grid_is_slerped(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", duration_s=3.0, imu_hz=100.0)
    inp = load_pose_inputs(take.path)
    assert inp.bone_valid.all()
    err = bone_error(inp, take)
    assert 0 < np.nanmax(err) < 2e-3  # slerp between 10 ms neighbours of a smooth motion


def test_applied_clock_offset_is_added(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", imu_offset_ns=40_000_000)
    inp = load_pose_inputs(take.path)
    assert inp.info["imu_offset_ns"] == 40_000_000
    assert np.nanmax(bone_error(inp, take)) < 1e-9


def test_gaps_invalid_short_holes_slerped(tmp_path) -> None:
    # tracker 4 (left forearm): a 0.5 s gap; tracker 6 (left thigh): a 50 ms hole
    take = write_synth_session(tmp_path / "s", drop={4: (2.0, 2.5), 6: (3.01, 3.06)})
    inp = load_pose_inputs(take.path)
    t_s = (inp.t_ns - T0) / 1e9
    k4 = 3  # SEGMENTS index of left_forearm
    inside = (t_s > 2.0) & (t_s < 2.49)
    assert not inp.bone_valid[inside, k4].any()
    assert inp.bone_valid[(t_s < 1.98) | (t_s > 2.5), k4].all()
    assert np.isnan(inp.R_world_B[inside, k4]).all()
    k6 = 5
    assert inp.bone_valid[:, k6].all()
    err = bone_error(inp, take)
    assert np.nanmax(err[:, k6]) < 5e-3  # slerp across 67 ms of smooth motion
    assert inp.info["bone_valid_fraction"]["left_forearm"] < 1.0


def test_uncalibrated_tracker_is_invalid(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", uncalibrated=(9,))
    inp = load_pose_inputs(take.path)
    assert not inp.bone_valid[:, 8].any() and inp.bone_valid[:, :8].all()
    assert inp.info["uncalibrated_segments"] == ["right_shin"]


def test_floor_fallback_from_head_height(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", floor_file=False)
    inp = load_pose_inputs(take.path)
    assert inp.info["floor"]["source"] == "head_height"
    assert abs(inp.floor_z - take.floor_z) < 0.3


def test_grid_cut_to_overlap(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s")
    replace_head_valid(take, slice(0, 30))  # first second of the head invalid
    inp = load_pose_inputs(take.path)
    assert inp.t_ns[0] == take.t_head_ns[30] and inp.head_valid.all()


@pytest.mark.parametrize("kind", ["calibration", "head", "pelvis_cal"])
def test_missing_input_one_line_errors(tmp_path, kind: str) -> None:
    kw = {"calibration": {"calibrate": False}, "head": {"head": False},
          "pelvis_cal": {"uncalibrated": (1,)}}[kind]
    take = write_synth_session(tmp_path / "s", duration_s=2.0, **kw)
    with pytest.raises(InputFileError) as e:
        load_pose_inputs(take.path)
    msg = str(e.value)
    assert "\n" not in msg and str(take.path) in msg
    want = {"calibration": "run roshi calibrate", "head": "import Aria/MPS data",
            "pelvis_cal": "pelvis"}[kind]
    assert want in msg


def test_not_a_session(tmp_path) -> None:
    with pytest.raises(InputFileError):
        load_pose_inputs(tmp_path / "nothing")


def test_estimate_world_yaw_robust_to_looking_around() -> None:
    rng = np.random.default_rng(4)
    N = 400
    from _pose_synth import R_CANON, rot
    heading = rng.uniform(-np.pi, np.pi, N)
    R_Wp_pel = rz(heading) @ R_CANON @ rot([1, 0, 0], rng.normal(0, 0.1, N))
    look = rng.normal(0, np.deg2rad(5), N)
    look[:80] = np.deg2rad(80)  # a fifth of the take spent looking far to one side
    yaw = np.deg2rad(-120.0)
    R_cpf = rz(yaw + heading + look) @ R_CANON @ rot([1, 0, 0], rng.normal(0, 0.2, N))
    est, info = estimate_world_yaw(R_Wp_pel, R_cpf)
    assert np.degrees(est) == pytest.approx(-120.0, abs=1.5)
    assert info["inlier_fraction"] == pytest.approx(0.8, abs=0.02)
    # the plain circular mean would be biased by ~16 degrees
    with pytest.raises(ValueError):
        estimate_world_yaw(R_Wp_pel[:5], R_cpf[:5])


def test_resample_bone_quats_rules() -> None:
    t = np.array([0, 10, 20, 200, 210], np.int64) * 1_000_000
    q = np.stack([rotvec_to_quat([0, 0, a]) for a in (0.0, 0.1, 0.2, 0.3, 0.4)])
    q[4] = np.nan
    grid = np.array([0, 5, 15, 20, 100, 205, 210, 300], np.int64) * 1_000_000
    out, ok = resample_bone_quats(t, q, grid, max_gap_ns=100_000_000)
    assert ok.tolist() == [True, True, True, True, False, False, False, False]
    assert np.allclose(out[1], rotvec_to_quat([0, 0, 0.05]))
    assert np.allclose(out[2], rotvec_to_quat([0, 0, 0.15]))
    out = np.delete(out, 2, axis=0)
    assert np.allclose(out[2], q[2])
    assert np.isnan(out[3]).all()
    # repeated stamps: the last sample of the repeat is used at the exact time
    t2 = np.array([0, 0, 10], np.int64)
    q2 = np.stack([random_quat(np.random.default_rng(i)) for i in range(3)])
    out2, ok2 = resample_bone_quats(t2, q2, np.array([0]), max_gap_ns=100)
    assert ok2[0] and np.allclose(quat_to_matrix(out2[0]), quat_to_matrix(q2[1]))


def test_info_is_json_ready(plain) -> None:
    inp = load_pose_inputs(plain.path)
    json.dumps(inp.info, allow_nan=False)
    assert Path(inp.session_dir) == plain.path


def test_head_lookup_and_offset_match_the_sync_stage(tmp_path) -> None:
    from roshi_engine.pose.inputs import HEAD_KINDS, imu_offset_ns
    from roshi_engine.sync.report import HEAD_KINDS as SYNC_KINDS
    from roshi_engine.sync.report import applied_offsets
    assert HEAD_KINDS == SYNC_KINDS
    for m in ({}, {"extra": {"sync": {"applied": {"imu_to_aria_ns": 123}}}},
              {"extra": {"sync": {"applied": {"imu_to_aria_ns": True}}}}):
        assert imu_offset_ns(m) == applied_offsets(m).get("imu_to_aria_ns", 0)


def test_no_time_overlap_names_both_ranges(tmp_path) -> None:
    from roshi_engine.aria.head import head_to_table, read_head_trajectory
    from roshi_engine.ingest.report import write_arrow_table
    from dataclasses import replace
    take = write_synth_session(tmp_path / "s", duration_s=2.0)
    path = take.path / "imports" / "aria" / "head_trajectory.arrow"
    head = read_head_trajectory(path)
    write_arrow_table(path, head_to_table(replace(head, t_utc_ns=head.t_utc_ns + 3600 * 10**9)))
    with pytest.raises(InputFileError, match="do not overlap in time") as e:
        load_pose_inputs(take.path)
    assert "\n" not in str(e.value) and str(e.value).count("Z") >= 4
