"""`roshi process` and `roshi export --format npz` from the command line on synthetic takes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from tests.engine._pose_synth import write_synth_session

from .conftest import run_roshi


def test_process_queue_skip_and_export(tmp_path: Path) -> None:
    root = tmp_path / "takes"
    good = write_synth_session(root / "a", duration_s=3.0, tilt=True, spine="chain")
    write_synth_session(root / "b", duration_s=2.0, calibrate=False)

    res = run_roshi("process", str(root), "--method", "imu-root", "--param", "root_source=chain")
    assert res.returncode == 1, (res.stdout, res.stderr)  # one take had bad input
    lines = res.stdout.splitlines()
    assert any(line.startswith("[1/2]") and "%" in line for line in lines)
    assert any(line.startswith("done ") and str(root / "a") in line for line in lines)
    bad = [line for line in lines if line.startswith("input error")]
    assert len(bad) == 1 and "roshi calibrate" in bad[0]
    assert lines[-1] == "imu-root: 1 done, 0 skipped, 1 failed"

    res = run_roshi("process", str(root / "a"), "--method", "imu-root", "--param",
                    "root_source=chain", "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout.splitlines()[-1])
    assert summary["counts"]["skipped"] == 1 and summary["takes"][0]["status"] == "skipped"

    out = tmp_path / "take.npz"
    res = run_roshi("export", str(root / "a"), "--format", "npz", "--out", str(out),
                    "--fps", "60")
    assert res.returncode == 0, res.stderr
    with np.load(out, allow_pickle=False) as z:
        meta = json.loads(str(z["metadata"]))
        assert z["joints_world"].shape == (181, 22, 3) and z["joints_world"].dtype == np.float32
        # exact IMU data and a spine that bends like imu-root assumes: the true joints
        assert np.abs(z["joints_world"][::2] - good.joints).max() < 1e-4
    assert meta["method"] == "imu-root" and meta["fps"] == 60.0
    assert meta["provenance"]["root_source"] == "chain"


def test_process_bad_input_exits_2(tmp_path: Path) -> None:
    write_synth_session(tmp_path / "s", duration_s=2.0, head=False)
    res = run_roshi("process", str(tmp_path / "s"), "--method", "imu-naive")
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert "import Aria/MPS data" in res.stdout
    res = run_roshi("export", str(tmp_path / "s"), "--format", "npz")
    assert res.returncode == 2
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("roshi: error: ") and "roshi process" in err[0]
