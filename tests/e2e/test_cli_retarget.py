"""`roshi retarget` end to end: a session with a pose result and markers -> CSV, npz, report."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "engine"))
from _retarget_synth import G1_DIR, synthetic_take  # noqa: E402

from roshi_engine.geometry.so3 import matrix_to_quat  # noqa: E402

ROSHI = [sys.executable, "-m", "roshi_engine.cli"]
T0 = 1_765_000_000_000_000_000

pytestmark = pytest.mark.skipif(not G1_DIR.is_dir(), reason=f"no G1 model at {G1_DIR}")


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("MENAGERIE_ROOT", None)
    return env


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    from roshi_engine.pose.result import PoseResult, save_pose_result
    from roshi_engine.session.markers import EVENTS_NAME, append_event_line, encode_event

    J, R, contacts, fps, R_local, sk = synthetic_take()
    T = J.shape[0]
    t_ns = T0 + np.round(np.arange(T) * 1e9 / fps).astype(np.int64)
    root = np.concatenate([matrix_to_quat(R[:, 0]), J[:, 0]], axis=1)
    valid = np.ones(T, dtype=bool)
    valid[50] = False  # one frame the method could not solve
    res = PoseResult(t_ns=t_ns, body_quats=matrix_to_quat(R_local), T_world_root=root,
                     joints_world=J, contacts=contacts, valid=valid, skeleton=sk,
                     method="imu-naive", provenance={"method": "imu-naive"})
    folder = tmp_path_factory.mktemp("retarget") / "take"
    folder.mkdir()
    save_pose_result(folder, res)
    for k, label in ((30, "squat"), (60, "leg lift")):
        append_event_line(folder / EVENTS_NAME, encode_event("marker", int(t_ns[k]),
                                                             {"label": label}))
    return folder


def test_retarget_writes_csv_npz_and_report(session, tmp_path):
    out = tmp_path / "g1" / "take.csv"
    r = subprocess.run([*ROSHI, "retarget", str(session), "--robot", "unitree_g1", "--out",
                        str(out), "--robot-model", str(G1_DIR)], capture_output=True, text=True,
                       env=_env(), timeout=180)
    assert r.returncode == 0, r.stderr
    assert "robot readiness (unitree_g1): PASS" in r.stdout
    assert "1 input frames were invalid" in r.stdout

    rows = [line.split(",") for line in out.read_text().splitlines()]
    assert len(rows) == 90 and {len(x) for x in rows} == {36}
    q = np.array(rows, dtype=float)
    assert np.allclose(np.linalg.norm(q[:, 3:7], axis=1), 1.0, atol=1e-7)

    with np.load(out.with_suffix(".npz"), allow_pickle=False) as z:
        assert z["qpos"].shape == (90, 36) and z["joint_names"].shape == (29,)
        assert z["t_ns"][0] == T0 and float(z["fps"]) == 30.0
        # the npz has MuJoCo's wxyz quaternion, the CSV xyzw
        assert np.allclose(np.abs(z["qpos"][:, 3]), np.abs(q[:, 6]), atol=1e-6)
    report = json.loads((tmp_path / "g1" / "take.report.json").read_text())
    assert [s["label"] for s in report["segments"]] == ["start", "squat", "leg lift"]
    assert report["source"]["segments_from"] == "markers" and report["pass"]

    from roshi_engine.export.retarget.report import load_readiness_report
    saved = load_readiness_report(session, "unitree_g1")
    assert saved["segments"] == report["segments"]
    assert (session / "retarget" / "unitree_g1" / "motion.npz").is_file()


def test_retarget_json_and_fps(session, tmp_path):
    out = tmp_path / "take.csv"
    r = subprocess.run([*ROSHI, "retarget", str(session), "--out", str(out), "--fps", "15",
                        "--robot-model", str(G1_DIR), "--json"], capture_output=True, text=True,
                       env=_env(), timeout=180)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout.strip().splitlines()[-1])
    assert doc["fps"] == 15.0 and doc["num_frames"] == 45
    assert set(doc["files"]) == {"csv", "npz", "report", "session_npz", "session_report"}
    assert len(out.read_text().splitlines()) == 45


@pytest.mark.skipif(importlib.util.find_spec("mujoco_menagerie") is not None,
                    reason="the mujoco_menagerie package is installed (it would download)")
def test_missing_robot_model_is_a_one_line_error(session, tmp_path):
    r = subprocess.run([*ROSHI, "retarget", str(session), "--out", str(tmp_path / "x.csv")],
                       capture_output=True, text=True, env=_env(), timeout=120,
                       cwd=tmp_path)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "no robot model for unitree_g1" in lines[0]
    assert "MENAGERIE_ROOT" in lines[0] and "--robot-model" in lines[0]
    assert not (tmp_path / "x.csv").exists()


def test_retarget_an_npz_export(session, tmp_path):
    from roshi_engine.export.npz import export_npz
    from roshi_engine.export.retarget.io import read_motion_npz
    from roshi_engine.export.retarget.pipeline import retarget_session

    npz = export_npz(session, tmp_path / "take.npz", fps=30.0)
    outcome = retarget_session(npz, out=tmp_path / "robot.csv", robot_model=G1_DIR)
    assert set(outcome.files) == {"csv", "npz", "report"}  # no session folder to write into
    assert outcome.report["source"]["kind"] == "npz" and outcome.report["pass"]
    motion = read_motion_npz(tmp_path / "robot.npz")
    assert motion["qpos"].shape == (90, 36) and motion["metadata"]["pose_method"] == "imu-naive"
    from roshi_engine.errors import RoshiError
    with pytest.raises(RoshiError, match="--out"):
        retarget_session(npz, robot_model=G1_DIR)
