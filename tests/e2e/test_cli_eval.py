"""`roshi eval` and `roshi import optitrack` from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from .conftest import run_roshi

# SMPL joint carried by each default Motive bone (motive.MOTIVE_BONES order).
_MOTIVE_FROM_SMPL = {
    "Hip": 0, "Ab": 3, "Chest": 9, "Neck": 12, "Head": 15,
    "LShoulder": 13, "LUArm": 16, "LFArm": 18, "LHand": 20,
    "RShoulder": 14, "RUArm": 17, "RFArm": 19, "RHand": 21,
    "LThigh": 1, "LShin": 4, "LFoot": 7, "LToe": 10,
    "RThigh": 2, "RShin": 5, "RFoot": 8, "RToe": 11,
}


def _one_line_error(res) -> None:
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("roshi: error: "), res.stderr


@pytest.mark.slow
def test_eval_synthetic_take_oracle_and_imu_naive(tmp_path):
    sessions = tmp_path / "takes"
    res = run_roshi("synth", "--motion", "walk", "--duration", "2", "--calibration-s", "10",
                    "--seed", "5", "--session", str(sessions / "walk"), timeout=180)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "out"
    res = run_roshi("eval", str(sessions), "--methods", "oracle,imu-naive", "--out", str(out),
                    "--json", timeout=300)
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    summary = doc["datasets"][0]["summary"]
    assert summary["oracle"]["status"] == "ok" and summary["oracle"]["mpjpe_cm"] < 1e-4
    assert summary["imu-naive"]["status"] in ("ok", "unavailable")
    if summary["imu-naive"]["status"] == "ok":
        assert summary["imu-naive"]["mpjpe_cm"] > 0.5
    assert "| method | takes |" in res.stdout and "| oracle | 0.0 / 0.0 |" in res.stdout
    assert (out / "table_iii.md").is_file() and (out / "takes.csv").is_file()
    assert (out / "plots" / "takes" / "walk.png").is_file()

    _one_line_error(run_roshi("eval", str(sessions), "--methods", "oracle,magic", "--out",
                              str(tmp_path / "o2")))
    _one_line_error(run_roshi("eval", str(tmp_path / "missing"), "--methods", "oracle",
                              "--out", str(tmp_path / "o3")))


def _motive_csv(path: Path, T: int = 30) -> Path:
    """A Motive CSV (mm, Y-up) of the default skeleton walking and turning."""
    from roshi_engine.body.fk import fk_numpy
    from roshi_engine.body.skeleton import default_skeleton
    from roshi_engine.evaluation.motive import MOTIVE_BONES, write_motive_csv
    from roshi_engine.geometry.so3 import so3_exp
    sk = default_skeleton(1.72)
    t = np.arange(T) / 30.0
    rv = np.zeros((T, 21, 3))
    rv[:, 0, 0] = 0.5 * np.sin(2 * np.pi * t)       # left hip swing
    rv[:, 1, 0] = -0.5 * np.sin(2 * np.pi * t)
    rv[:, 3, 0] = 0.4 * (1 + np.sin(2 * np.pi * t))  # left knee
    rv[:, 15, 2] = -1.2                              # arms down
    rv[:, 16, 2] = 1.2
    rv[:, 17, 1] = 0.5                               # elbows bent
    R_loc = so3_exp(rv)
    R_root = so3_exp(np.stack([np.full(T, np.pi / 2), np.zeros(T), 0.3 * t], axis=1))
    t_root = np.stack([0.8 * t, 0.1 * t, np.full(T, 0.93)], axis=1)
    J, _ = fk_numpy(R_root, t_root, R_loc, sk.offsets_m)          # Z-up world
    P_zup = J[:, [_MOTIVE_FROM_SMPL[b] for b in MOTIVE_BONES]]
    P_yup = np.stack([P_zup[..., 0], P_zup[..., 2], -P_zup[..., 1]], axis=-1)
    return write_motive_csv(path, P_yup * 1000.0, units="mm", fps=30.0,
                            capture_start="2024-05-02 03.04.05.000 PM")


@pytest.mark.slow
def test_import_optitrack_then_eval_oracle(tmp_path):
    csv_path = _motive_csv(tmp_path / "take.csv")
    session = tmp_path / "real" / "take1"
    res = run_roshi("import", "optitrack", str(csv_path), "--session", str(session),
                    "--timezone", "+02:00", "--json", timeout=300)
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    assert doc["frames"] == 30 and doc["fps"] == 30.0 and doc["units"] == "mm"
    assert doc["start_utc_ns"] == 1714655045000000000          # 13:04:05 UTC
    assert doc["mean_residual_cm"] < 1.0                       # SMPL spine2 vs the midpoint
    with np.load(session / "gt.npz", allow_pickle=False) as z:
        assert z["joints_world"].shape == (30, 22, 3) and z["scored_joints"].all()
        assert json.loads(str(z["metadata"]))["world"] == "mocap"
    _one_line_error(run_roshi("import", "optitrack", str(csv_path), "--session", str(session)))

    out = tmp_path / "out"
    res = run_roshi("eval", str(tmp_path / "real"), "--methods", "oracle,oracle-fk", "--out",
                    str(out), "--json", timeout=120)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.strip().splitlines()[-1])["datasets"][0]["summary"]
    s = summary["oracle"]
    assert s["status"] == "ok" and s["mpjpe_cm"] < 1e-4 and s["frames"] == 30
    # the fitted ground truth is body-model FK: its rotations reproduce its joints
    assert summary["oracle-fk"]["mpjpe_cm"] < 1e-3 and summary["oracle-fk"]["jae_deg"] < 1e-2

    bad = tmp_path / "bad.csv"
    bad.write_text("not,a,motive,file\n")
    _one_line_error(run_roshi("import", "optitrack", str(bad), "--session",
                              str(tmp_path / "x")))


@pytest.mark.parametrize("args", [["--height", "9"], ["--rate-hz", "0"]])
def test_import_optitrack_bad_options(tmp_path, args):
    csv_path = _motive_csv(tmp_path / "take.csv", T=5)
    _one_line_error(run_roshi("import", "optitrack", str(csv_path), "--session",
                              str(tmp_path / "s"), "--timezone", "UTC", *args))
