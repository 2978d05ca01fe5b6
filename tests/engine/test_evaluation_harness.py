"""The evaluation harness and report: metric plumbing on hand-computed cases, the oracle (ground
truth against itself scores zero), failing/unavailable methods in the table, one tiny synthetic
take end to end (oracle and imu-naive)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from roshi_engine.body import topology as smpl
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.evaluation import harness
from roshi_engine.evaluation.harness import (EvalConfig, align_yaw, parse_methods,
                                             run_evaluation, score_prediction)
from roshi_engine.evaluation.report import cell, table_iii_markdown

T0 = 1_700_000_000_000_000_000
DT = 33_333_333


def _gt(T: int = 60, cal_frames: int = 20, seed: int = 0) -> dict:
    """A moving skeleton-like point set at 30 Hz (world Z up), first `cal_frames` calibration."""
    rng = np.random.default_rng(seed)
    base = rng.normal(0.0, 0.3, (22, 3))
    base[:, 2] += 1.0
    t = np.arange(T) / 30.0
    J = base[None] + np.stack([0.5 * t, 0.2 * np.sin(t), 0.0 * t], axis=1)[:, None, :]
    J = J + 0.05 * np.sin(3 * t)[:, None, None] * rng.normal(size=(1, 22, 3))
    ts = T0 + np.arange(T, dtype=np.int64) * DT
    return {"timestamps_ns": ts, "joints_world": J, "scored_joints": np.ones(22, bool),
            "fps": 30.0, "calibration_end_ns": int(ts[cal_frames]), "floor_z": 0.0,
            "metadata": {}}


def test_gt_against_itself_is_zero():
    gt = _gt()
    rep, curves = score_prediction(gt, {"timestamps_ns": gt["timestamps_ns"],
                                        "joints_world": gt["joints_world"]})
    assert rep.mpjpe_cm == 0.0 and rep.jae_deg == 0.0 and rep.pa_mpjpe_cm < 1e-9
    assert rep.bone_direction_error_deg == 0.0 and rep.root_trajectory_error_cm == 0.0
    assert rep.coverage == 1.0
    assert rep.num_gt_frames == 40 and rep.num_scored_frames == 40   # calibration excluded
    assert curves["t_s"][0] == 0.0 and len(curves["arms"]) == 40
    assert np.all(curves["legs"] == 0.0)


def test_hand_computed_offset_and_missing_frames():
    gt = _gt()
    P = gt["joints_world"] + np.array([0.03, 0.0, -0.04])            # 5 cm everywhere
    valid = np.ones(60, bool)
    valid[30:40] = False                                              # 10 scored frames missing
    t_pred = gt["timestamps_ns"] + 10_000_000                         # 10 ms late: still matched
    rep, curves = score_prediction(gt, {"timestamps_ns": t_pred, "joints_world": P,
                                        "valid": valid})
    assert rep.mpjpe_cm == pytest.approx(5.0)
    assert rep.root_trajectory_error_cm == pytest.approx(5.0)
    assert rep.aligned_root_trajectory_error_cm == pytest.approx(0.0, abs=1e-9)
    assert rep.jae_deg == pytest.approx(0.0, abs=1e-9)
    assert rep.bone_direction_error_deg == pytest.approx(0.0, abs=1e-6)
    assert rep.pa_mpjpe_cm == pytest.approx(0.0, abs=1e-9)
    assert rep.num_scored_frames == 30 and rep.coverage == 1.0
    assert np.isnan(curves["arms"][10:20]).all() and curves["arms"][0] == pytest.approx(5.0)
    # every other frame predicted, 25 ms late: the nearest prediction of half the frames is
    # 25 ms away, of the others 8.3 ms (within the 20 ms tolerance)
    rep1, _ = score_prediction(gt, {"timestamps_ns": gt["timestamps_ns"][::2] + 25_000_000,
                                    "joints_world": P[::2]})
    assert rep1.coverage == pytest.approx(0.5)
    # a minute late: nothing within the tolerance
    rep2, _ = score_prediction(gt, {"timestamps_ns": gt["timestamps_ns"] + 60_000_000_000,
                                    "joints_world": P})
    assert rep2.coverage == 0.0 and rep2.num_scored_frames == 0 and np.isnan(rep2.mpjpe_cm)
    # half the take predicted: coverage 0.5
    rep3, _ = score_prediction(gt, {"timestamps_ns": gt["timestamps_ns"][:40],
                                    "joints_world": P[:40]})
    assert rep3.coverage == pytest.approx(0.5)


def test_scored_joints_mask_and_bend_angle():
    gt = _gt()
    gt["scored_joints"] = np.ones(22, bool)
    gt["scored_joints"][smpl.LEFT_WRIST] = False
    P = gt["joints_world"].copy()
    P[:, smpl.LEFT_WRIST] += 1.0                                       # unscored: ignored
    rep, _ = score_prediction(gt, {"timestamps_ns": gt["timestamps_ns"], "joints_world": P})
    assert rep.mpjpe_cm == 0.0 and rep.jae_deg == 0.0


def test_yaw_alignment_for_real_takes():
    gt = _gt()
    gt["metadata"] = {"world": "mocap"}
    a = np.radians(30.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    P = gt["joints_world"] @ R.T + np.array([2.0, -1.0, 0.0])
    pred = {"timestamps_ns": gt["timestamps_ns"], "joints_world": P}
    auto, _ = score_prediction(gt, pred)                               # auto -> yaw
    assert auto.mpjpe_cm == pytest.approx(0.0, abs=1e-6)
    none, _ = score_prediction(gt, pred, align="none")
    assert none.mpjpe_cm > 50.0
    moved = align_yaw(P, gt["joints_world"], np.ones(60, bool))
    np.testing.assert_allclose(moved, gt["joints_world"], atol=1e-9)
    with pytest.raises(RoshiError):
        score_prediction(gt, pred, align="sideways")


def test_parse_methods():
    assert parse_methods("imu-naive, oracle,imu-naive") == ("imu-naive", "oracle")
    assert parse_methods("all")[0] == "imu-naive" and len(parse_methods("all")) == 5
    with pytest.raises(RoshiError, match="unknown method"):
        parse_methods("imu-naive,magic")


def test_datasets_errors(tmp_path):
    with pytest.raises(InputFileError, match="no session with gt.npz"):
        run_evaluation([str(tmp_path)], EvalConfig(methods=("oracle",)))
    with pytest.raises(RoshiError, match="--mocap-root"):
        run_evaluation(["bandai-namco:dev-mini"], EvalConfig(methods=("oracle",)))
    with pytest.raises(InputFileError):
        run_evaluation([str(tmp_path / "nope")], EvalConfig(methods=("oracle",)))


# ---------------------------------------------------------------------------------------------
# a tiny synthetic take end to end


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> Path:
    from roshi_engine.evaluation.synth import SynthConfig, run_synth
    root = tmp_path_factory.mktemp("eval")
    run_synth(motion_kind="walk", duration_s=2.0, session=root / "sessions" / "walk",
              config=SynthConfig(calibration_s=10.0, seed=3, mps_rate_hz=60.0))
    return root


def test_oracle_on_synthetic_take_is_zero_and_report_files(take, tmp_path, monkeypatch):
    real = harness._method_unavailable

    def fake_unavailable(m):
        return "not installed here" if m == "roshi" else real(m)

    def fake_run(session, method, config):
        raise RuntimeError("boom")

    monkeypatch.setattr(harness, "_method_unavailable", fake_unavailable)
    monkeypatch.setattr(harness, "_run_method", fake_run)
    monkeypatch.setattr(harness, "_ensure_calibrated", lambda s: "")
    out = tmp_path / "out"
    rep = run_evaluation([str(take / "sessions")],
                         EvalConfig(methods=("oracle", "imu-root", "roshi", "oracle-fk"),
                                    out_dir=str(out)))
    d = rep.datasets[0]
    oracle = d.summary("oracle")
    assert oracle["status"] == "ok" and oracle["mpjpe_cm"] < 1e-4 and oracle["jae_deg"] < 1e-3
    assert oracle["coverage"] == 1.0 and oracle["frames"] > 50
    # procedural ground truth is FK on the skeleton in its metadata
    fk = d.summary("oracle-fk")
    assert fk["status"] == "ok" and fk["mpjpe_cm"] < 1e-3 and fk["jae_deg"] < 1e-2
    assert d.summary("imu-root")["status"] == "failed"
    assert d.summary("roshi")["status"] == "unavailable"
    md = table_iii_markdown(rep)
    rows = [r for r in md.splitlines() if r.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["oracle", "imu-root", "roshi", "oracle-fk"]
    assert "| imu-root | failed |" in md and "| roshi | not available |" in md
    assert "0.0 / 0.0" in md
    for f in ("table_iii.md", "table_iii.csv", "details.md", "takes.csv", "results.json"):
        assert (out / f).is_file(), f
    assert (out / "plots" / "sessions" / "walk.png").stat().st_size > 1000
    with (out / "takes.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok", "failed", "unavailable", "ok"]
    assert "boom" in rows[1]["message"]
    doc = json.loads((out / "results.json").read_text())
    assert doc["datasets"][0]["summary"]["oracle"]["mpjpe_cm"] < 1e-4
    # the oracle leaves no pseudo-result in the session
    assert not (take / "sessions" / "walk" / "pose" / "oracle").exists()
    assert not (take / "sessions" / "walk" / "pose" / "oracle-fk").exists()


def test_imu_naive_on_synthetic_take(take, tmp_path):
    from roshi_engine.pose.methods import method_available
    if not method_available("imu-naive"):
        pytest.skip("imu-naive is not available")
    rep = run_evaluation([str(take / "sessions")],
                         EvalConfig(methods=("imu-naive", "oracle"), out_dir=None, plots=False))
    s = rep.datasets[0].summary("imu-naive")
    assert s["status"] == "ok", rep.datasets[0].takes[0].message
    # the naive root sits a fixed distance below the head: errors of centimetres to decimetres
    assert 1.0 < s["mpjpe_cm"] < 60.0 and 0.0 < s["jae_deg"] < 30.0
    assert s["coverage"] > 0.9
    assert "/" in cell(s)


def test_cell_text():
    assert cell({"status": "ok", "mpjpe_cm": 9.64, "jae_deg": 12.04}) == "9.6 / 12.0"
    assert cell({"status": "partial", "mpjpe_cm": 1, "jae_deg": 2, "ok_takes": 3,
                 "takes": 4}) == "1.0 / 2.0 (3/4 takes)"
    assert cell({"status": "unavailable"}) == "not available"
