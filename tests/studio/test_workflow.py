"""The whole studio workflow against a real engine process, its virtual suit and its job
worker (pytest-qt, offscreen): connect → 9 cards live → record 5 s (with "Recalibrate now"
on the live take) → stop → session listed → calibrate a synthetic take with the wizard
(`roshi synth --motion walk`) → process it (imu-naive) from the browser → play and scrub →
Open in Rerun (spawn=False: the .rrd is written) → export npz. Screenshots of each screen."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from PySide6.QtCore import QPoint, Qt
from PySide6.QtWidgets import QWizard

from roshi_engine.export.npz import read_export_npz
from tests.studio.conftest import REPO, screenshot
from tests.studio.test_studio_workflow import OK_TIMEOUT_MS, start_suit

JOB_TIMEOUT_MS = 120_000
"""Generous: the machine running the tests may be busy (this is not a timing assertion)."""


def _synth(session) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
    return subprocess.Popen(
        [sys.executable, "-m", "roshi_engine.cli", "synth", "--motion", "walk", "--duration",
         "3", "--calibration-s", "8", "--seed", "7", "--session", str(session)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, cwd=str(REPO))


def _click(qtbot, button) -> None:
    assert button.isEnabled(), button.text()
    qtbot.mouseClick(button, Qt.MouseButton.LeftButton)


def test_record_calibrate_process_play_export(qtbot, studio, tmp_path):
    synth_dir = studio.root / "synth-walk"
    synth = _synth(synth_dir)  # runs while we record (the CLI, as a user would)
    try:
        _workflow(qtbot, studio, tmp_path, synth, synth_dir)
    finally:
        if synth.poll() is None:
            synth.kill()
            synth.wait(10)


def _workflow(qtbot, studio, tmp_path, synth, synth_dir) -> None:
    w = studio()
    start_suit(qtbot, w, faults=False)
    assert len(w.trackers.cards) == 9

    # -- record 5 s, with a one-click recalibration on the live take --------------------------
    w.recording.subject_id.setText("W01")
    w.recording.toggle()
    qtbot.waitUntil(lambda: w.recording.recording, timeout=10000)
    take = w.recording.state.session_dir
    qtbot.waitUntil(lambda: w.recording.state.elapsed_s >= 1.0, timeout=10000)
    assert w.trackers.recalibrate_button.isEnabled()
    w.recalibrate.hold_s = 1
    ended = []
    w.recalibrate.finished.connect(lambda o: ended.append(("done", o)))
    w.recalibrate.failed.connect(lambda e: ended.append(("failed", e)))
    _click(qtbot, w.trackers.recalibrate_button)
    qtbot.waitUntil(lambda: bool(ended), timeout=JOB_TIMEOUT_MS)
    cmd = w.recalibrate.last_command
    assert cmd is not None and cmd.session == take and cmd.method == "pose"
    kind, what = ended[0]
    # the virtual suit may or may not hold still: either a new version or the reason why not
    if kind == "done":
        assert w.trackers.cards[1].advice_status in ("pass", "warn", "fail")
        assert f"v{what['version']}" in w.trackers.cards[1].advice.text()
    else:
        assert "recalibration failed" in w.trackers.notice.text()
        assert take not in w.trackers.notice.text()
        assert what  # one line saying why
    assert w.recording.recording  # the take goes on
    qtbot.waitUntil(lambda: w.recording.state.elapsed_s >= 5.0, timeout=20000)
    screenshot(w, "workflow_recording")
    w.recording.toggle()
    qtbot.waitUntil(lambda: not w.recording.recording, timeout=10000)
    if kind == "done":  # the version made mid-take survives the end of the take
        manifest = json.loads((take and open(f"{take}/session.json").read()) or "{}")
        assert [c["version"] for c in manifest["extra"]["calibration"]] == [what["version"]]

    w.tabs.setCurrentWidget(w.sessions)
    qtbot.waitUntil(lambda: any(e["path"] == take for e in w.sessions.entries), timeout=10000)

    # -- the synthetic take -----------------------------------------------------------------
    out, _ = synth.communicate(timeout=180)
    if synth.returncode != 0 and ("invalid choice" in out or "No module named" in out):
        pytest.skip(f"`roshi synth` is not available in this build: {out.strip()[-200:]}")
    assert synth.returncode == 0, out
    w.sessions.refresh()
    qtbot.waitUntil(lambda: any(e["path"] == str(synth_dir) for e in w.sessions.entries),
                    timeout=10000)
    assert w.sessions.select_path(str(synth_dir))
    entry = w.sessions.entry(str(synth_dir))
    assert entry["calibrations"] == [] and entry["pose_methods"] == []

    # -- calibrate with the wizard (vision: the synthetic phone video's tags) -----------------
    _click(qtbot, w.sessions.calibrate_button)
    wiz = w.wizard
    assert wiz is not None and wiz.session_dir == str(synth_dir)
    wiz.method_page.buttons["vision"].setChecked(True)
    _click(qtbot, wiz.button(QWizard.WizardButton.NextButton))
    _click(qtbot, wiz.button(QWizard.WizardButton.NextButton))
    qtbot.waitUntil(lambda: wiz.solve_page.outcome is not None
                    or wiz.solve_page.error is not None, timeout=JOB_TIMEOUT_MS)
    assert wiz.solve_page.error is None, wiz.solve_page.error
    oc = wiz.solve_page.outcome
    assert oc["method"] == "vision" and len(oc["trackers"]) == 9
    assert wiz.solve_page.table.rowCount() == 9
    greens = sum(s == "enough" for s in wiz.solve_page.counters.states.values())
    passes = sum(t["status"] == "pass" for t in oc["trackers"])
    assert greens >= passes >= 7  # the synthetic video shows (nearly) every tag
    screenshot(wiz, "workflow_wizard_solve")
    _click(qtbot, wiz.button(QWizard.WizardButton.NextButton))
    _click(qtbot, wiz.button(QWizard.WizardButton.FinishButton))
    qtbot.waitUntil(lambda: bool(w.sessions.entry(str(synth_dir)).get("calibrations")),
                    timeout=10000)
    assert w.sessions.entry(str(synth_dir))["calibrations"][-1]["version"] == oc["version"]

    # -- process (imu-naive) from the browser -------------------------------------------------
    assert w.sessions.select_path(str(synth_dir))
    w.sessions.method.setCurrentText("imu-naive")
    _click(qtbot, w.sessions.process_button)
    qtbot.waitUntil(lambda: "imu-naive" in (w.sessions.entry(str(synth_dir))
                                            .get("pose_methods") or []),
                    timeout=JOB_TIMEOUT_MS)
    done = [e for e in w.jobs_panel.events if e.kind == "process"]
    assert done and done[0].state == "done"
    assert w.sessions.select_path(str(synth_dir))
    qtbot.waitUntil(lambda: w.sessions.info is not None
                    and w.sessions.info.get("path") == str(synth_dir), timeout=20000)
    screenshot(w, "workflow_sessions")
    w.tabs.setCurrentWidget(w.jobs_panel)
    screenshot(w, "workflow_jobs")

    # -- play and scrub -----------------------------------------------------------------------
    w.tabs.setCurrentWidget(w.sessions)
    _click(qtbot, w.sessions.play_button)
    pb = w.playback
    assert w.tabs.currentWidget() is pb
    assert pb.track is not None and pb.track.method == "imu-naive"
    assert pb.track.num_frames > 100
    assert [c["version"] for c in pb.timeline.calibrations] == [oc["version"]]
    x = int(pb.timeline.x_of(pb.timeline.t0_ns + int(0.6 * (pb.timeline.t1_ns
                                                             - pb.timeline.t0_ns))))
    qtbot.mouseClick(pb.timeline, Qt.MouseButton.LeftButton, pos=QPoint(x, 40))
    assert pb.frame > 0
    assert abs(pb.plots.cursor_value() - (pb.t_ns - pb.t0_ns) / 1e9) < 1e-6
    screenshot(w, "workflow_playback")

    # -- Open in Rerun (no viewer offscreen: the .rrd is written) -----------------------------
    pb.rerun_spawn = False
    rrd = []
    pb.rerun_written.connect(rrd.append)
    _click(qtbot, pb.rerun_button)
    qtbot.waitUntil(lambda: bool(rrd), timeout=JOB_TIMEOUT_MS)
    assert rrd[0].endswith(".rrd") and os.path.isfile(rrd[0]), rrd

    # -- export npz ---------------------------------------------------------------------------
    w.tabs.setCurrentWidget(w.sessions)
    assert w.sessions.select_path(str(synth_dir))
    _click(qtbot, w.sessions.export_button)
    dlg = w.export_dialog
    assert dlg is not None
    dlg.format.setCurrentText("npz")
    target = tmp_path / "walk.npz"
    dlg.out.setText(str(target))
    dlg._out_edited = True
    got = []
    dlg.exported.connect(got.append)
    _click(qtbot, dlg.export_button)
    qtbot.waitUntil(lambda: bool(got) or "failed" in dlg.status.text(),
                    timeout=JOB_TIMEOUT_MS)
    assert got == [str(target)], dlg.status.text()
    d = read_export_npz(target)
    T = d["timestamps_ns"].shape[0]
    assert T > 100 and d["joints_world"].shape == (T, 22, 3)
    assert w.settings.value("export/format") == "npz"
    screenshot(dlg, "workflow_export")
    dlg.close()
    assert OK_TIMEOUT_MS  # the suit helpers are shared with test_studio_workflow
