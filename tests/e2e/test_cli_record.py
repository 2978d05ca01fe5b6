"""The `roshi` CLI end to end: record over a pty, kill -9 recovery, identify, one-line errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from roshi_engine.session.reader import open_session

from .conftest import REPO, ROSHI, run_roshi


def _env():
    return dict(os.environ, PYTHONPATH=str(REPO))


def test_record_with_duration_and_markers(tmp_path, suit_factory):
    suit, port = suit_factory(protocol="binary")
    sess = tmp_path / "take"
    proc = subprocess.Popen([*ROSHI, "record", "--port", port, "--session", str(sess),
                             "--duration", "2.5", "--subject", "P01", "--height", "1.8"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=_env(), cwd=REPO)
    time.sleep(1.5)
    proc.stdin.write("m jump\n")  # on a pipe a line is a key press: "m" + label
    proc.stdin.flush()
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "9/9 trackers" in out
    session = open_session(sess)
    assert session.manifest["subject"]["name"] == "P01"
    assert session.manifest["subject"]["height_m"] == 1.8
    assert [m["label"] for m in session.markers()] == ["jump"]
    assert len(session.samples()) > 9 * 100 * 1.5
    # a marker afterwards, at seconds from the start
    res = run_roshi("marker", str(sess), "--at", "1.0", "--label", "after")
    assert res.returncode == 0, res.stderr
    labels = [m["label"] for m in open_session(sess).markers()]
    assert labels == ["after", "jump"] or sorted(labels) == ["after", "jump"]


def test_kill_9_loses_at_most_the_last_flush(tmp_path, suit_factory):
    suit, port = suit_factory(protocol="binary")
    sess = tmp_path / "take"
    proc = subprocess.Popen([*ROSHI, "record", "--port", port, "--session", str(sess),
                             "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=_env(), cwd=REPO)
    time.sleep(3.0)
    assert proc.poll() is None, proc.stderr.read()
    t_kill_ns = time.time_ns()
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    session = open_session(sess)
    assert session.recovered
    assert session.manifest["state"] == "recovered"
    samples = session.samples()
    assert len(samples) > 9 * 100 * 1.5
    # at most the last 100 ms flush interval (plus one read/tick and scheduling slack) is missing
    missing_s = (t_kill_ns - samples.t_arrival_ns.max()) / 1e9
    assert missing_s < 0.4, missing_s
    assert "recovered" in [e["kind"] for e in session.events()]
    info = json.loads(run_roshi("info", str(sess), "--json").stdout)
    assert info["recovered"] is True
    # opening again is idempotent
    assert open_session(sess).recovered


def test_identify_reaches_the_tracker(suit_factory):
    suit, port = suit_factory(protocol="binary")
    res = run_roshi("tracker", "identify", "left_forearm", "--port", port)
    assert res.returncode == 0, res.stderr
    assert "ok" in res.stdout
    assert [i[0] for i in suit.identified] == [4]
    res = run_roshi("tracker", "set-rate", "3", "50", "--port", port)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("args", [
    ("record", "--port", "/dev/does-not-exist", "--session", "{tmp}/s"),
    ("info", "{tmp}/missing"),
    ("info", "{tmp}/bad"),
    ("marker", "{tmp}/bad", "--at", "soon", "--label", "x"),
    ("status", "--port", "/dev/does-not-exist", "--once"),
    ("profile", "{tmp}/bad.toml"),
])
def test_user_errors_are_one_line_exit_2(tmp_path, args):
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "session.json").write_text('{"format": "roshi-session", "format_vers')
    (tmp_path / "bad.toml").write_text('name = "x"\nprotocol = "ascii"\n')
    res = run_roshi(*(a.replace("{tmp}", str(tmp_path)) for a in args))
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("roshi: error: "), res.stderr
    assert "Traceback" not in res.stderr


def test_demo_command_runs(tmp_path):
    res = run_roshi("demo", "--duration", "3", "--out", str(tmp_path), "--no-pipeline", timeout=90)
    assert res.returncode == 0, res.stderr
    assert "9/9 trackers" in res.stdout
    (sess,) = [p for p in tmp_path.iterdir() if p.name.startswith("demo-")]
    samples = open_session(sess).samples()
    assert np.unique(samples.tracker_id).tolist() == list(range(1, 10))
    assert "roshi studio" in res.stdout


@pytest.mark.slow
def test_demo_pipeline_runs_the_whole_chain(tmp_path, capsys):
    """make demo's second half: synth → calibrate → process → export → score (no external data)."""
    from roshi_engine.commands import _demo_method, demo_pipeline
    s = demo_pipeline(tmp_path / "take", motion="walk", duration_s=6.0)
    out = capsys.readouterr().out
    method = _demo_method()
    assert (s / "pose" / method / "pose.npz").is_file()
    assert (s / "exports" / f"{method}.npz").is_file()
    line = [ln for ln in out.splitlines() if "against the synthetic ground truth" in ln][0]
    mpjpe = float(line.split("MPJPE ")[1].split(" cm")[0])
    assert 0.0 < mpjpe < 15.0, line


def test_status_once_prints_the_tracker_table(suit_factory):
    suit, port = suit_factory(protocol="ascii")
    res = run_roshi("status", "--port", port, "--once")
    assert res.returncode == 0, res.stderr
    assert "protocol: ascii" in res.stdout
    for seg in ("pelvis", "left_forearm", "right_shin"):
        assert seg in res.stdout
    assert "9/9 trackers" in res.stdout


def test_tags_sheet_from_the_cli(tmp_path):
    res = run_roshi("tags", "--out", str(tmp_path / "sheet.pdf"))
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "sheet.pdf").read_bytes().startswith(b"%PDF")
    _ = run_roshi("tags", "--out", str(tmp_path / "x.pdf"), "--ids", "0-99")
    assert _.returncode == 2 and len(_.stderr.strip().splitlines()) == 1


def test_studio_subcommand_passes_options_through():
    res = run_roshi("studio", "--help")
    assert res.returncode == 0, res.stderr
    assert "--sessions-root" in res.stdout and "--runtime-dir" in res.stdout


def test_view_writes_an_rrd_the_reader_opens(tmp_path, suit_factory):
    import rerun as rr
    from .conftest import Capture
    suit, port = suit_factory(protocol="binary")
    cap = Capture(port, tmp_path / "take")
    time.sleep(1.0)
    suit.stop()
    cap.finish()
    res = run_roshi("view", str(tmp_path / "take"), "--no-viewer")
    assert res.returncode == 0, res.stderr
    rrd = tmp_path / "take" / "viz" / "session.rrd"
    assert res.stdout.strip() == str(rrd)
    reader = rr.experimental.RrdReader(str(rrd))
    assert reader is not None


def test_calibrate_says_what_the_data_allows(tmp_path, suit_factory):
    from .conftest import Capture
    suit, port = suit_factory(protocol="binary")  # walking, no still pose, no camera
    cap = Capture(port, tmp_path / "take")
    time.sleep(1.0)
    suit.stop()
    cap.finish()
    res = run_roshi("calibrate", str(tmp_path / "take"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "--method pose" in lines[0] and "roshi import roshi" in lines[0]
