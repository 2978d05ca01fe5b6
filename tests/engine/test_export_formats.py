"""AMASS, BVH and CSV exports: round trips through their readers (roshi's BVH reader, numpy,
pandas) on a synthetic motion built by forward kinematics, and `roshi export` dispatch on a
recorded session with a saved pose result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roshi_engine.body.fk import fk_numpy
from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.body.topology import JOINT_NAMES
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.evaluation.bvh import forward_kinematics, read_bvh, to_z_up
from roshi_engine.export import FORMATS, export_session
from roshi_engine.export.formats.amass import POSE_DIM, amass_arrays, read_amass, write_amass
from roshi_engine.export.formats.bvh_writer import bvh_text, file_order, write_bvh
from roshi_engine.export.formats.csv_export import csv_header, read_csv_export, write_csv
from roshi_engine.export.formats.motion import (BodyMotion, filled_motion, frame_rate_hz,
                                                global_quats, resample_motion)
from roshi_engine.geometry.so3 import (geodesic_distance, matrix_to_quat, quat_conjugate,
                                       quat_multiply, quat_to_matrix, quat_to_rotvec,
                                       rotvec_to_quat)

T0 = 1_800_000_000_000_000_000


def synthetic_motion(T: int = 40, fps: float = 30.0, seed: int = 0, *,
                     invalid: tuple[int, ...] = ()) -> BodyMotion:
    """A smooth random motion: an upright (Z-up) body turning and walking, joints by FK."""
    rng = np.random.default_rng(seed)
    sk = default_skeleton(1.75)
    s = np.linspace(0.0, 1.0, T)[:, None, None]
    a, b = rng.normal(scale=0.6, size=(2, 1, 21, 3))
    body_quats = rotvec_to_quat(a + np.sin(4.0 * s) * b)
    up = rotvec_to_quat(np.array([np.pi / 2, 0.0, 0.0]))       # body y -> world z
    yaw = rotvec_to_quat(np.stack([np.zeros(T), np.zeros(T), np.linspace(0, 5, T)], 1))
    q_root = quat_multiply(yaw, quat_multiply(up, rotvec_to_quat(
        0.2 * np.sin(3.0 * s[:, 0]) * np.array([1.0, 0.5, -0.3]))))
    t_root = np.stack([np.linspace(0, 2, T), np.sin(np.linspace(0, 3, T)), np.full(T, 0.95)], 1)
    joints, _ = fk_numpy(quat_to_matrix(q_root), t_root, quat_to_matrix(body_quats),
                         sk.offsets_m)
    valid = np.ones(T, bool)
    valid[list(invalid)] = False
    T_root = np.concatenate([q_root, t_root], 1)
    bq = body_quats.copy()
    bq[~valid] = np.nan
    T_root[~valid] = np.nan
    joints[~valid] = np.nan
    contacts = rng.uniform(size=(T, 21)).astype(np.float32)
    t_ns = T0 + np.round(np.arange(T) * 1e9 / fps).astype(np.int64)
    return BodyMotion(t_ns=t_ns, body_quats=bq, T_world_root=T_root, joints_world=joints,
                      offsets_m=sk.offsets_m, betas=np.arange(16) * 0.1, contacts=contacts,
                      valid=valid, method="synthetic", provenance={"seed": seed})


def _same_rotation(q1: np.ndarray, q2: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.all(geodesic_distance(q1, q2) < tol))


# -------------------------------------------------------------------------------------------
# BodyMotion helpers


def test_motion_global_quats_match_fk():
    m = synthetic_motion()
    _, R = fk_numpy(quat_to_matrix(m.T_world_root[:, :4]), m.T_world_root[:, 4:],
                    quat_to_matrix(m.body_quats), m.offsets_m)
    assert _same_rotation(global_quats(m.T_world_root[:, :4], m.body_quats), matrix_to_quat(R),
                          1e-7)


def test_frame_rate_and_resample():
    m = synthetic_motion(T=61, fps=30.0)
    assert m.fps == 30.0 and frame_rate_hz(m.t_ns[:1]) == 30.0
    assert resample_motion(m, 30.0) is m
    r = resample_motion(m, 10.0)
    assert r.fps == 10.0 and len(r) == 21
    np.testing.assert_array_equal(r.t_ns, m.t_ns[::3])
    np.testing.assert_allclose(r.joints_world, m.joints_world[::3], atol=1e-9)
    assert _same_rotation(r.body_quats, m.body_quats[::3], 1e-7)
    up = resample_motion(m, 60.0)      # halfway frames: slerp of the neighbours
    mid = quat_multiply(m.body_quats[0], rotvec_to_quat(0.5 * quat_to_rotvec(
        quat_multiply(quat_conjugate(m.body_quats[0]), m.body_quats[1]))))
    assert _same_rotation(up.body_quats[1], mid, 1e-7)


def test_resample_invalid_neighbours_and_fill():
    m = synthetic_motion(T=30, invalid=(10,))
    assert not m.valid[10] and m.valid.sum() == 29
    r = resample_motion(m, 60.0)
    assert not r.valid[19] and not r.valid[20] and not r.valid[21] and r.valid[18]
    f = filled_motion(m)
    assert np.all(np.isfinite(f.joints_world)) and not f.valid[10]
    np.testing.assert_array_equal(f.joints_world[10], m.joints_world[9])
    first_bad = synthetic_motion(T=5, invalid=(0, 1))
    np.testing.assert_array_equal(filled_motion(first_bad).T_world_root[0],
                                  first_bad.T_world_root[2])
    with pytest.raises(InputFileError):
        filled_motion(synthetic_motion(T=3, invalid=(0, 1, 2)))


def test_motion_shape_errors():
    m = synthetic_motion(T=5)
    with pytest.raises(ValueError, match="body_quats"):
        BodyMotion(t_ns=m.t_ns, body_quats=m.body_quats[:, :20], T_world_root=m.T_world_root,
                   joints_world=m.joints_world, offsets_m=m.offsets_m)


# -------------------------------------------------------------------------------------------
# AMASS


def test_amass_layout_and_values(tmp_path):
    m = synthetic_motion(invalid=(5,))
    path = write_amass(m, tmp_path / "take.npz")
    d = read_amass(path)
    T = len(m)
    assert d["poses"].shape == (T, POSE_DIM) and d["trans"].shape == (T, 3)
    assert d["betas"].shape == (16,) and d["dmpls"].shape == (T, 8)
    assert d["gender"] == "neutral" and d["mocap_framerate"] == 30.0
    np.testing.assert_array_equal(d["timestamps_ns"], m.t_ns)
    assert not d["valid"][5] and d["valid"].sum() == T - 1
    np.testing.assert_array_equal(d["poses"][:, 66:], 0.0)          # hands
    np.testing.assert_allclose(d["betas"], m.betas)
    ok = m.valid
    np.testing.assert_allclose(d["trans"][ok], m.T_world_root[ok, 4:])
    np.testing.assert_allclose(d["trans"][5], m.T_world_root[4, 4:])  # held frame
    # root orientation = world <- pelvis, body joints = SMPL local rotations
    assert _same_rotation(rotvec_to_quat(d["poses"][ok, :3]), m.T_world_root[ok, :4])
    assert _same_rotation(rotvec_to_quat(d["poses"][ok, 3:66].reshape(-1, 21, 3)),
                          m.body_quats[ok])
    # an SMPL-style FK of (poses, trans) puts the joints where the motion has them
    J, _ = fk_numpy(quat_to_matrix(rotvec_to_quat(d["poses"][:, :3])), d["trans"],
                    quat_to_matrix(rotvec_to_quat(d["poses"][:, 3:66].reshape(-1, 21, 3))),
                    m.offsets_m)
    np.testing.assert_allclose(J[ok], m.joints_world[ok], atol=1e-9)
    meta = d["metadata"]
    assert meta["method"] == "synthetic" and meta["provenance"] == {"seed": 0}
    with np.load(path, allow_pickle=False) as z:   # every array pickle-free
        assert all(z[k].dtype != object for k in z.files)


def test_amass_pelvis_offset():
    m = synthetic_motion(T=4)
    off = np.array([0.001, -0.25, 0.03])
    a = amass_arrays(m, pelvis_offset_m=off)
    np.testing.assert_allclose(a["trans"], m.T_world_root[:, 4:] - off)
    np.testing.assert_allclose(a["pelvis_offset_m"], off)


def test_amass_reader_errors(tmp_path):
    np.savez(tmp_path / "bad.npz", poses=np.zeros((3, 10)), trans=np.zeros((3, 3)),
             betas=np.zeros(16), mocap_framerate=30.0, gender="neutral")
    with pytest.raises(InputFileError, match="poses"):
        read_amass(tmp_path / "bad.npz")
    np.savez(tmp_path / "nokey.npz", poses=np.zeros((3, 156)))
    with pytest.raises(InputFileError, match="trans"):
        read_amass(tmp_path / "nokey.npz")
    with pytest.raises(InputFileError, match="no such file"):
        read_amass(tmp_path / "none.npz")


# -------------------------------------------------------------------------------------------
# BVH


def _bvh_joints_world(path: Path) -> tuple[np.ndarray, object]:
    b = read_bvh(path, units="cm", up_axis="y")
    Rs, ps = forward_kinematics(b)
    Rw, pw = to_z_up(Rs, ps, "y")
    idx = [b.joint_names.index(n) for n in JOINT_NAMES]
    return pw[:, idx], b


def test_bvh_round_trip_fk_within_1mm(tmp_path):
    m = synthetic_motion(T=45, fps=30.0)
    path = write_bvh(m, tmp_path / "take.bvh")
    J, b = _bvh_joints_world(path)
    assert b.fps == 30.0 and b.num_frames == 45
    assert set(b.joint_names) == set(JOINT_NAMES) and b.joint_names[0] == "pelvis"
    assert b.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation",
                             "Yrotation")
    assert all(c == ("Zrotation", "Xrotation", "Yrotation") for c in b.channels[1:])
    assert len(b.end_site_parents) == 5
    err = np.linalg.norm(J - m.joints_world, axis=-1).max()
    assert err < 1e-3, err
    assert err < 1e-5       # 6 decimals of cm and degrees: far below a millimetre
    # offsets: the skeleton, in cm, in the Y-up rest frame (= the canonical body frame)
    for k, j in enumerate(file_order()):
        np.testing.assert_allclose(b.offsets[b.joint_names.index(JOINT_NAMES[j])],
                                   m.offsets_m[j], atol=1e-8)
    # auto-detection of units and up axis agrees (what other tools see)
    auto = read_bvh(path)
    assert auto.units == "cm" and auto.up_axis == "y"


def test_bvh_gimbal_lock_and_held_frames(tmp_path):
    m = synthetic_motion(T=6, invalid=(3,))
    bq = np.array(m.body_quats)
    bq[1, 17] = rotvec_to_quat(np.array([np.pi / 2, 0.0, 0.0]))   # x = 90 deg in ZXY
    bq[2, 17] = rotvec_to_quat(np.array([-np.pi / 2, 0.0, 0.3]))
    T_root = m.T_world_root.copy()
    joints, _ = fk_numpy(quat_to_matrix(np.nan_to_num(T_root[:, :4], nan=1.0)),
                         np.nan_to_num(T_root[:, 4:]), quat_to_matrix(np.nan_to_num(bq, nan=1.0)),
                         m.offsets_m)
    m2 = BodyMotion(t_ns=m.t_ns, body_quats=bq, T_world_root=T_root, joints_world=joints,
                    offsets_m=m.offsets_m, valid=m.valid)
    J, _ = _bvh_joints_world(write_bvh(m2, tmp_path / "g.bvh"))
    ok = m2.valid
    assert np.abs(J[ok] - joints[ok]).max() < 1e-5
    np.testing.assert_allclose(J[3], J[2], atol=1e-9)      # the invalid frame holds frame 2


def test_bvh_text_is_blender_shaped():
    text = bvh_text(synthetic_motion(T=3))
    lines = text.splitlines()
    assert lines[0] == "HIERARCHY" and lines[1] == "ROOT pelvis"
    i = lines.index("MOTION")
    assert lines[i + 1] == "Frames: 3" and lines[i + 2].startswith("Frame Time: 0.0333")
    assert len(lines[i + 3].split()) == 6 + 21 * 3
    assert text.count("{") == text.count("}") == 22 + 5


# -------------------------------------------------------------------------------------------
# CSV


def test_csv_round_trip_and_pandas(tmp_path):
    m = synthetic_motion(T=20, invalid=(4,))
    path = write_csv(m, tmp_path / "take.csv")
    d = read_csv_export(path)
    np.testing.assert_array_equal(d["timestamps_ns"], m.t_ns)
    np.testing.assert_array_equal(d["valid"], m.valid)
    for key in ("T_world_root", "joints_world", "body_quats"):
        np.testing.assert_allclose(d[key], getattr(m, key), rtol=1e-8, atol=1e-9,
                                   equal_nan=True)
    assert np.isnan(d["joints_world"][4]).all()
    header = csv_header()
    assert len(header) == 159 and header[:3] == ["timestamp_ns", "valid", "root_qw"]
    assert header[9:12] == ["pelvis_x", "pelvis_y", "pelvis_z"]
    assert header[-4:] == ["right_wrist_qw", "right_wrist_qx", "right_wrist_qy", "right_wrist_qz"]
    import pandas as pd
    df = pd.read_csv(path)
    assert list(df.columns) == header and len(df) == 20
    assert df["timestamp_ns"].dtype == np.int64 and int(df["timestamp_ns"][0]) == m.t_ns[0]
    np.testing.assert_allclose(df["left_knee_z"].to_numpy(), m.joints_world[:, 4, 2], rtol=1e-8,
                               equal_nan=True)


def test_csv_reader_errors(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("timestamp_ns,valid,foo\n1,1,2\n")
    with pytest.raises(InputFileError, match="root_qw"):
        read_csv_export(p)
    good = write_csv(synthetic_motion(T=2), tmp_path / "ok.csv")
    lines = good.read_text().splitlines()
    good.write_text("\n".join([lines[0], lines[1] + ",3", lines[2]]) + "\n")
    with pytest.raises(InputFileError, match="line 2"):
        read_csv_export(good)


# -------------------------------------------------------------------------------------------
# the format table and session-level exports


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    from roshi_engine.link.profile import reference_profile
    from roshi_engine.pose.result import PoseResult, save_pose_result
    from roshi_engine.session.recorder import SessionRecorder
    root = tmp_path_factory.mktemp("export")
    rec = SessionRecorder.create(root / "take", profile=reference_profile(), protocol="binary",
                                 port="sim", timestamps={"method": "device"},
                                 utc_clock=lambda: T0 - 1000)
    rec.close()
    m = synthetic_motion(T=31, fps=30.0, invalid=(7,))
    save_pose_result(root / "take", PoseResult(
        t_ns=m.t_ns, body_quats=m.body_quats, T_world_root=m.T_world_root,
        joints_world=m.joints_world, contacts=m.contacts, valid=m.valid,
        skeleton=default_skeleton(1.75), method="imu-naive", provenance={"test": True}))
    return root / "take"


def test_format_table_rows_resolve():
    import importlib
    for name in ("amass", "bvh", "csv", "mcap", "robot-episode"):
        row = FORMATS[name]
        assert callable(getattr(importlib.import_module(row.module), row.function))


def test_session_exports(session, tmp_path):
    m = synthetic_motion(T=31, fps=30.0, invalid=(7,))
    a = read_amass(export_session(session, "amass", tmp_path / "a" / "t.npz"))
    assert a["poses"].shape == (31, 156) and a["metadata"]["method"] == "imu-naive"
    np.testing.assert_allclose(a["trans"][m.valid], m.T_world_root[m.valid, 4:], atol=1e-9)
    J, _ = _bvh_joints_world(export_session(session, "bvh", tmp_path / "t.bvh"))
    # the pose result stores joints as float32: compare at that precision
    assert np.abs(J[m.valid] - m.joints_world[m.valid]).max() < 1e-5
    c = read_csv_export(export_session(session, "csv", tmp_path / "t.csv", fps=15.0))
    np.testing.assert_array_equal(c["timestamps_ns"], m.t_ns[::2])   # 15 Hz: every 2nd frame
    default = export_session(session, "bvh")
    assert default == session / "exports" / "imu-naive.bvh" and default.is_file()


def test_session_export_rejects_foreign_options(session, tmp_path):
    with pytest.raises(RoshiError, match="--blur-faces"):
        export_session(session, "csv", tmp_path / "x.csv", blur_faces=True)
    with pytest.raises(InputFileError, match="no pose result"):
        export_session(session, "bvh", tmp_path / "x.bvh", method="roshi")
    assert json.loads(json.dumps(FORMATS["amass"].ext)) == "amass.npz"


MOCAP = (Path(__file__).resolve().parents[2].parent / "shared" / "data" / "motion" /
         "bandai-namco" / "dataset-1" / "dataset-1_walk_normal_001.bvh")


@pytest.mark.skipif(not MOCAP.is_file(), reason="shared mocap sample not present")
def test_real_mocap_through_bvh_and_amass(tmp_path):
    """Real motion (Bandai Namco walk, mapped to SMPL): exported BVH and AMASS reproduce the FK
    joints within 1 mm."""
    from roshi_engine.body.skeleton import skeleton_from_joints
    from roshi_engine.body.topology import PARENTS
    from roshi_engine.evaluation.skeleton_map import read_bvh_as_smpl
    sm = read_bvh_as_smpl(MOCAP)
    n = 90
    Rq = sm.R_world_B[:n]
    local = np.stack([quat_multiply(quat_conjugate(Rq[:, PARENTS[j]]), Rq[:, j])
                      for j in range(1, 22)], axis=1)
    sk = skeleton_from_joints(sm.joints_world[:n])
    joints, _ = fk_numpy(quat_to_matrix(Rq[:, 0]), sm.joints_world[:n, 0], quat_to_matrix(local),
                         sk.offsets_m)
    m = BodyMotion(t_ns=T0 + np.round(np.arange(n) * 1e9 / sm.fps).astype(np.int64),
                   body_quats=local, T_world_root=np.concatenate([Rq[:, 0],
                                                                  sm.joints_world[:n, 0]], 1),
                   joints_world=joints, offsets_m=sk.offsets_m)
    J, b = _bvh_joints_world(write_bvh(m, tmp_path / "walk.bvh"))
    assert b.fps == sm.fps
    assert np.linalg.norm(J - joints, axis=-1).max() < 1e-5     # the 1 mm goal, with margin
    a = read_amass(write_amass(m, tmp_path / "walk.npz"))
    Ja, _ = fk_numpy(quat_to_matrix(rotvec_to_quat(a["poses"][:, :3])), a["trans"],
                     quat_to_matrix(rotvec_to_quat(a["poses"][:, 3:66].reshape(-1, 21, 3))),
                     sk.offsets_m)
    assert np.linalg.norm(Ja - joints, axis=-1).max() < 1e-6
    # the skeleton stands on the mocap's joints: within a few cm of the real ones
    assert np.linalg.norm(J - sm.joints_world[:n], axis=-1).mean() < 0.05


def test_cli_export_formats_and_flags(session, tmp_path, capsys):
    from roshi_engine.cli import main
    out = tmp_path / "cli.bvh"
    assert main(["export", str(session), "--format", "bvh", "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1]) == {"path": str(out),
                                                                    "format": "bvh"}
    J, _ = _bvh_joints_world(out)
    assert J.shape == (31, 22, 3)
    assert main(["export", str(session), "--format", "csv", "--out", str(tmp_path / "c.csv"),
                 "--blur-faces"]) == 2
    assert "--blur-faces" in capsys.readouterr().err
    assert main(["export", str(session), "--format", "npz", "--out", str(tmp_path / "n.npz"),
                 "--no-imu"]) == 2
    ep = tmp_path / "ep"
    assert main(["export", str(session), "--format", "robot-episode", "--out", str(ep),
                 "--task", "walking", "--consent", "yes", "--video", "none"]) == 0
    doc = json.loads((ep / "roshi" / "episode.json").read_text())
    assert doc["consent"] == "yes"
    assert (ep / "meta" / "tasks.jsonl").read_text().strip() == json.dumps(
        {"task_index": 0, "task": "walking"})
