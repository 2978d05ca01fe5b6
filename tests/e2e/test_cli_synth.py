"""`roshi synth` on the command line: session + gt.npz, calibrate, recording layout, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from roshi_engine.evaluation.synth import GT_KEYS, read_gt
from roshi_engine.geometry.so3 import geodesic_distance_matrix
from roshi_engine.session.reader import open_session

from .conftest import run_roshi

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
CLIP = DATA / "motion" / "bandai-namco" / "dataset-2" / "dataset-2_walk_normal_003.bvh"


def _one_line_error(res) -> str:
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("roshi: error: "), res.stderr
    return lines[0]


@pytest.mark.skipif(not CLIP.is_file(), reason="Bandai Namco BVH clips missing")
def test_synth_mocap_session_then_calibrate(tmp_path):
    S = tmp_path / "take"
    res = run_roshi("synth", str(CLIP), "--session", str(S), "--duration", "3",
                    "--calibration-s", "8", "--seed", "2", "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    assert doc["layout"] == "session" and doc["gt"] == str(S / "gt.npz")
    assert doc["calibration_s"] == 8.0 and doc["num_frames"] == 240 + 91
    gt = read_gt(S / "gt.npz")
    assert set(GT_KEYS) <= set(gt)
    assert open_session(S).state == "closed"
    res = run_roshi("calibrate", str(S))
    assert res.returncode == 0, res.stderr
    assert "calibration v1 (vision): pass" in res.stdout
    v1 = json.loads((S / "calibration" / "v1.json").read_text())
    for tid, tr in v1["trackers"].items():
        e = np.degrees(geodesic_distance_matrix(np.asarray(tr["R_B_S"]),
                                                gt["R_B_S"][int(tid) - 1]))
        assert e < 3.0, (tid, e)


def test_synth_procedural_roshi_layout_imports(tmp_path):
    rec = tmp_path / "rec"
    res = run_roshi("synth", "--motion", "squat", "--duration", "2", "--calibration-s", "6",
                    "--layout", "roshi", "--out", str(rec), "--noise-scale", "0.5")
    assert res.returncode == 0, res.stderr
    assert "procedural:squat" in res.stdout and "ground truth" in res.stdout
    assert (rec / "imu" / "imu_data.csv").is_file() and (rec / "gt.npz").is_file()
    meta = read_gt(rec / "gt.npz")["metadata"]
    assert meta["config"]["noise_scale"] == 0.5
    res = run_roshi("import", "roshi", str(rec), "--session", str(tmp_path / "s"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "s" / "imports" / "roshi_reference" / "head_trajectory.arrow").is_file()


def test_synth_errors_are_one_line(tmp_path):
    line = _one_line_error(run_roshi("synth", str(tmp_path / "missing.bvh"), "--session",
                                     str(tmp_path / "s")))
    assert "missing.bvh" in line
    assert not (tmp_path / "s").exists()
    _one_line_error(run_roshi("synth", "--motion", "walk", "--layout", "roshi", "--session",
                              str(tmp_path / "s")))
    _one_line_error(run_roshi("synth", "--session", str(tmp_path / "s")))  # no motion at all
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")
    line = _one_line_error(run_roshi("synth", str(bad), "--session", str(tmp_path / "s")))
    assert "bad.bvh" in line
