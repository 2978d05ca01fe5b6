"""Retargeting to the Unitree G1: model lookup, scaling, IK constraints, CSV/npz files."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from _retarget_synth import BANDAI, G1_DIR, synthetic_take

from roshi_engine.errors import InputFileError
from roshi_engine.export.retarget.ik import (RetargetConfig, TendonLimit, robot_qpos,
                                             retarget_motion)
from roshi_engine.export.retarget.io import (csv_rows_to_qpos, qpos_to_csv_rows,
                                             read_motion_csv, read_motion_npz, write_motion_csv,
                                             write_motion_npz)
from roshi_engine.export.retarget.model import find_robot_model, load_robot_model
from roshi_engine.export.retarget.robots import UNITREE_G1, get_robot
from roshi_engine.export.retarget.targets import contact_phases
from roshi_engine.geometry.so3 import matrix_to_quat

pytestmark = pytest.mark.skipif(not G1_DIR.is_dir(), reason=f"no G1 model at {G1_DIR}")


@pytest.fixture(scope="module")
def g1():
    return load_robot_model(UNITREE_G1, G1_DIR)


@pytest.fixture(scope="module")
def take():
    return synthetic_take()


@pytest.fixture(scope="module")
def result(g1, take):
    J, R, contacts, fps, _, _ = take
    return retarget_motion(J, R, contacts, fps, g1)


# --- model lookup -------------------------------------------------------------------------------


def test_missing_model_is_one_line_naming_where_it_looked():
    with pytest.raises(InputFileError) as e:
        find_robot_model(UNITREE_G1, None, environ={}, allow_package=False)
    msg = str(e.value)
    assert "\n" not in msg
    assert "--robot-model" in msg and "MENAGERIE_ROOT" in msg and "mujoco_menagerie" in msg
    assert "offline" in msg


def test_menagerie_root_and_folder_lookup(tmp_path):
    (tmp_path / "unitree_g1").symlink_to(G1_DIR)
    path, source = find_robot_model(UNITREE_G1, None, environ={"MENAGERIE_ROOT": str(tmp_path)},
                                    allow_package=False)
    assert source == "MENAGERIE_ROOT" and path.name == "scene_g1_29dof.xml"
    path, source = find_robot_model(UNITREE_G1, G1_DIR)
    assert source == "robot_model" and path.parent.name == "scenes"
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="holds none of"):
        find_robot_model(UNITREE_G1, tmp_path / "empty")
    with pytest.raises(InputFileError, match="does not exist"):
        find_robot_model(UNITREE_G1, tmp_path / "nowhere")


def test_mujoco_menagerie_package_is_used_when_installed(monkeypatch):
    import sys
    from types import SimpleNamespace

    asked = []

    def get(name):
        asked.append(name)
        scene = str(G1_DIR / "scenes" / "scene_g1_29dof.xml")
        return SimpleNamespace(default_scene="scene",
                               spec=lambda entry: mujoco.MjSpec.from_file(scene))

    monkeypatch.setitem(sys.modules, "mujoco_menagerie", SimpleNamespace(get=get))
    rm = load_robot_model(UNITREE_G1, None, environ={})
    assert asked == ["unitree_g1"] and rm.source == "mujoco_menagerie" and rm.path == ""
    assert len(rm.joint_names) == 29

    def broken(name):
        raise ConnectionError("no network")

    monkeypatch.setitem(sys.modules, "mujoco_menagerie", SimpleNamespace(get=broken))
    with pytest.raises(InputFileError, match="could not provide unitree_g1.*offline"):
        load_robot_model(UNITREE_G1, None, environ={})


def test_bare_robot_mjcf_compiles_with_an_added_floor():
    rm = load_robot_model(UNITREE_G1, G1_DIR / "g1_29dof.xml")
    assert rm.model.geom_type[rm.floor_geom] == mujoco.mjtGeom.mjGEOM_PLANE
    assert len(rm.joint_names) == 29 and rm.joint_names[0] == "left_hip_pitch_joint"
    assert rm.model.nmesh == 0  # visual meshes dropped


def test_unknown_robot_is_a_user_error():
    with pytest.raises(Exception, match="unknown robot"):
        get_robot("atlas")


def test_tpose_puts_the_arms_straight_out_sideways(g1):
    d = mujoco.MjData(g1.model)
    d.qpos[:] = robot_qpos(g1, UNITREE_G1.tpose)
    mujoco.mj_kinematics(g1.model, d)

    def pos(b):
        return d.xpos[g1.model.body(b).id]

    for side, y in (("left", 1.0), ("right", -1.0)):
        upper = pos(f"{side}_elbow_link") - pos(f"{side}_shoulder_roll_link")
        fore = pos(f"{side}_wrist_yaw_link") - pos(f"{side}_elbow_link")
        for v in (upper, fore):
            cos = v @ np.array([0.0, y, 0.0]) / np.linalg.norm(v)
            assert np.degrees(np.arccos(cos)) < 3.0


# --- the IK on a synthetic take ----------------------------------------------------------------


def test_scale_is_the_leg_length_ratio(result):
    # G1 pelvis 0.757 m above its ankles; the default 1.75 m body: about 0.92 m
    assert 0.75 < result.targets.scale < 0.9


def test_joint_and_tendon_limits_are_kept(result, g1):
    m = g1.model
    q = result.qpos[:, 7:]
    rng = m.jnt_range[1:]
    assert np.all(q >= rng[:, 0] - 1e-6) and np.all(q <= rng[:, 1] + 1e-6)
    tl = TendonLimit(m)
    L = tl.lengths(result.qpos)
    assert tl.count == 8 and np.all(L <= tl.hi + 1e-6) and np.all(L >= tl.lo - 1e-6)


def test_joint_speeds_are_within_the_limits(result, g1):
    vmax = np.array([UNITREE_G1.max_velocity[n] for n in g1.joint_names])
    speed = np.abs(np.diff(result.qpos[:, 7:], axis=0)) * result.fps
    assert np.all(speed <= vmax * (1 + 1e-6))


def test_feet_stay_planted_within_1cm_during_contacts(result):
    names = result.targets.anchor_names
    planted = result.targets.planted
    assert planted[:, 0].sum() > 30 and planted[:, 1].all()
    for f, anchor in enumerate(("left_ankle", "right_ankle")):
        p = result.anchor_positions[:, names.index(anchor)]
        mask = planted[:, f]
        edges = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
        for s, e in zip(np.where(edges == 1)[0], np.where(edges == -1)[0]):
            drift = np.linalg.norm(p[s:e] - p[s], axis=-1)
            assert drift.max() < 0.01, (anchor, s, e, drift.max())
            # flat on the floor: the ankle at the robot's standing ankle height
            assert np.all(np.abs(p[s:e, 2] - 0.035) < 0.005)


def test_no_penetration_and_targets_tracked(result, g1):
    m, d = g1.model, mujoco.MjData(g1.model)
    for q in result.qpos:
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[:d.ncon]:
            if g1.floor_geom in (c.geom1, c.geom2):
                assert c.dist > -0.003
    err = np.linalg.norm(result.anchor_positions - result.targets.positions, axis=-1)
    tracked = [result.targets.anchor_names.index(t.anchor) for t in UNITREE_G1.tasks
               if t.position_cost > 0]
    assert err[:, tracked].mean() < 0.03
    assert result.qp_failures == 0


def test_squat_lowers_the_robot(result):
    z = result.qpos[:, 2]
    t = np.arange(len(z)) / result.fps
    assert z[t < 0.9].min() > 0.75            # standing: pelvis near 0.79 m
    assert z[(t > 1.4) & (t < 1.6)].max() < z[t < 0.9].min() - 0.05


def test_heading_and_floor_height_of_the_world_carry_over(g1, take):
    from roshi_engine.geometry.so3 import heading_angle, so3_exp

    J, R, contacts, fps, _, _ = take
    yaw = np.radians(120.0)
    R_z = so3_exp(np.array([0.0, 0.0, yaw]))
    offset = np.array([5.0, -3.0, 1.2])  # a SLAM world whose floor is at z = 1.2
    r = retarget_motion(J[:40] @ R_z.T + offset, R_z @ R[:40], contacts[:40], fps, g1,
                        config=RetargetConfig(init_iterations=40))
    base_yaw = np.degrees(heading_angle(r.qpos[:, 3:7]))
    assert np.all(np.abs(((base_yaw - 120.0) + 180.0) % 360.0 - 180.0) < 5.0)
    ankles = [r.targets.anchor_names.index(n) for n in ("left_ankle", "right_ankle")]
    assert np.allclose(r.anchor_positions[:, ankles, 2], 0.035, atol=0.003)  # robot floor z = 0
    start = R_z @ (J[0, 0] - np.array([0.0, 0.0, J[0, 0, 2]])) + offset
    assert np.allclose(r.qpos[0, :2], start[:2], atol=0.05)  # starts where the human started


def test_quaternion_bone_rotations_give_the_same_motion(g1, take):
    J, R, contacts, fps, _, _ = take
    cfg = RetargetConfig(init_iterations=20)
    a = retarget_motion(J[:8], R[:8], contacts[:8], fps, g1, config=cfg)
    b = retarget_motion(J[:8], matrix_to_quat(R[:8]), contacts[:8], fps, g1, config=cfg)
    assert np.allclose(a.qpos, b.qpos, atol=1e-9)
    with pytest.raises(ValueError, match="non-finite"):
        J2 = J[:8].copy()
        J2[3, 5] = np.nan
        retarget_motion(J2, R[:8], contacts[:8], fps, g1, config=cfg)


def test_contact_phases_bridge_gaps_and_drop_blips():
    p = np.array([0, 1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 1, 0, 0, 1, 1, 1, 1], dtype=float)
    m = contact_phases(p, threshold=0.5, min_frames=3, max_gap_frames=1)
    assert m.tolist() == [False] + [True] * 7 + [False] * 6 + [True] * 4


@pytest.mark.skipif(not BANDAI.is_dir(), reason="no Bandai Namco mocap in shared data")
def test_real_mocap_walk_keeps_feet_and_hands_apart(g1):
    from roshi_engine.evaluation.skeleton_map import read_bvh_as_smpl
    from roshi_engine.export.retarget.report import readiness_report
    from roshi_engine.export.retarget.targets import estimate_foot_contacts

    # a walk with the hands held together in front: the G1's hand capsules must not interpenetrate
    mo = read_bvh_as_smpl(BANDAI / "dataset-1_walk_not-confident_001.bvh")
    J, R = mo.joints_world[:90], mo.R_world_B[:90]
    c = estimate_foot_contacts(mo.joints_world, mo.fps)[:90]
    res = retarget_motion(J, R, c, mo.fps, g1)
    s = readiness_report(res)["summary"]
    assert s["foot_skate_cm"]["planted_frames"] > 60 and s["foot_skate_cm"]["max"] < 1.0
    assert s["penetration_cm"]["max"] < 0.5
    assert s["self_collision"]["frames"] == 0
    assert s["joint_limit"]["frames"] == 0 and s["velocity"]["frames"] == 0
    assert s["tracking"]["position_cm"]["mean"] < 4.0


# --- files --------------------------------------------------------------------------------------


def test_csv_layout(tmp_path, result):
    path = write_motion_csv(tmp_path / "take.csv", result.qpos)
    lines = path.read_text().splitlines()
    assert len(lines) == result.num_frames
    rows = np.array([[float(x) for x in ln.split(",")] for ln in lines])  # no header line
    assert rows.shape[1] == 7 + 29
    assert np.allclose(np.linalg.norm(rows[:, 3:7], axis=1), 1.0, atol=1e-7)
    # xyzw: the scalar part is the last of the four (MuJoCo's qpos has it first)
    q = result.qpos[:, 3:7] / np.linalg.norm(result.qpos[:, 3:7], axis=1, keepdims=True)
    q = q * np.sign(q[:, :1])  # the synthetic take faces +x: w stays far from 0
    assert np.allclose(rows[:, 6], q[:, 0], atol=1e-7)
    assert np.allclose(rows[:, 3:6], q[:, 1:4], atol=1e-7)
    assert np.allclose(rows[:, :3], result.qpos[:, :3], atol=1e-6)
    assert np.allclose(rows[:, 7:], result.qpos[:, 7:], atol=1e-6)
    back = read_motion_csv(path, num_joints=29)
    assert np.allclose(back[:, 7:], result.qpos[:, 7:], atol=1e-6)
    with pytest.raises(InputFileError, match="columns"):
        read_motion_csv(path, num_joints=23)


def test_csv_rows_normalise_quaternions_without_sign_flips():
    q = np.zeros((4, 36))
    # a turn about z past 180°: w changes sign between frames 1 and 2
    q[:, 3:7] = [[-2.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.0, 0.995], [-0.1, 0.0, 0.0, 0.995],
                 [0.3, 0.0, 0.0, -0.954]]
    rows = qpos_to_csv_rows(q)
    quat = rows[:, 3:7]
    assert np.allclose(np.linalg.norm(quat, axis=1), 1.0)
    assert np.allclose(quat[0], [0, 0, 0, 1])                   # xyzw, first frame qw >= 0
    assert np.all(np.sum(quat[1:] * quat[:-1], axis=1) > 0)     # no flips
    assert np.allclose(np.abs(csv_rows_to_qpos(rows)[:, 3:7]),
                       np.abs(q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)))


def test_npz_round_trip_and_validation(tmp_path, result):
    path = write_motion_npz(tmp_path / "motion.npz", qpos=result.qpos,
                            joint_names=result.joint_names, t_ns=result.t_ns, fps=result.fps,
                            robot=result.robot, metadata=result.provenance)
    d = read_motion_npz(path)
    assert d["joint_names"] == result.joint_names and d["qpos"].shape == (result.num_frames, 36)
    assert d["t_ns"].dtype == np.int64 and d["fps"] == 30.0 and d["robot"] == "unitree_g1"
    assert d["metadata"]["model_sha256"] == result.model.sha256
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "t_ns"}
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(InputFileError, match="t_ns"):
        read_motion_npz(tmp_path / "bad.npz")


def test_config_switches_reach_the_solver(g1, take):
    J, R, contacts, fps, _, _ = take
    cfg = dataclasses.replace(RetargetConfig(), collision_avoidance=False, floor_limit=False,
                              init_iterations=10)
    r = retarget_motion(J[:5], R[:5], contacts[:5], fps, g1, config=cfg)
    assert r.config.collision_avoidance is False and r.qpos.shape == (5, 36)
