"""The calibration wizard, "Recalibrate now" and the drift check against a fake engine: the
method choice reaches the calibrate job, guidance per method, progress, per-tag counters and
the quality table with reasons from the job's outcome, failures said in words, accept; the
mid-take recalibration (countdown, pose job from the click time) and the monitor's suggestion
on the tracker cards."""

from __future__ import annotations

import time

from PySide6.QtCore import QSettings, Qt
from PySide6.QtWidgets import QWizard

from roshi_engine.service import messages as m
from roshi_studio.qt_bridge import EngineBridge
from roshi_studio.qt_jobs import JobWatcher
from roshi_studio.qt_main_window import MainWindow
from roshi_studio.qt_wizard import CalibrationWizard
from tests.studio.conftest import screenshot
from tests.studio.fakes import FakeConnector, state, statuses
from tests.studio.job_fakes import JobClient, job_bridge, outcome, wait_job

SESSION = "/data/take7"


def make_wizard(qtbot, method="vision"):
    bridge, client = job_bridge(qtbot)
    watcher = JobWatcher(bridge)
    w = CalibrationWizard(watcher, SESSION, method)
    qtbot.addWidget(w)
    w.show()
    return w, client


def next_page(qtbot, w) -> None:
    qtbot.mouseClick(w.button(QWizard.WizardButton.NextButton), Qt.MouseButton.LeftButton)


def test_wizard_vision_solve_quality_and_accept(qtbot):
    w, client = make_wizard(qtbot)
    assert w.method_page.buttons["vision"].isChecked()
    screenshot(w, "wizard_method")
    w.method_page.from_t.setText("2.5")
    next_page(qtbot, w)
    assert w.currentPage() is w.guidance_page
    text = w.guidance_page.text.text()
    assert "roshi import roshi" in text and "roshi tags" in text
    screenshot(w, "wizard_guidance")
    next_page(qtbot, w)
    jid, cmd = wait_job(qtbot, client, "calibrate")
    assert (cmd.session, cmd.method, cmd.from_t) == (SESSION, "vision", "2.5")
    assert not w.button(QWizard.WizardButton.NextButton).isEnabled()  # nothing solved yet
    client.progress(jid, 0.5, "matching detections")
    qtbot.waitUntil(lambda: w.solve_page.progress.value() == 500, timeout=2000)
    assert "matching detections" in w.solve_page.state.text()
    assert set(w.solve_page.counters.states.values()) == {"unknown"}
    client.finish(jid, {"lines": ["calibration v3 (vision): fail"],
                        "outcome": outcome(3, bad="left_forearm")})
    qtbot.waitUntil(lambda: w.solve_page.outcome is not None, timeout=2000)
    table = w.solve_page.table
    assert table.rowCount() == 9
    assert table.status_of("left_forearm") == "fail"
    assert table.status_of("pelvis") == "pass"
    row = next(r for r in range(9) if table.item(r, 1).text() == "left forearm")
    assert "turn it toward the camera" in table.item(row, 6).text()
    assert table.item(row, 2).text() == "\u2715 fail"  # symbol and word, not colour alone
    counters = w.solve_page.counters
    assert counters.states[4] == "few" and counters.states[1] == "enough"
    assert sum(s == "enough" for s in counters.states.values()) == 8
    assert "tag 3" in counters.tiles[4].text() and "4 frames" in counters.tiles[4].text()
    assert "v3" in w.solve_page.state.text() and "fail" in w.solve_page.state.text()
    assert w.button(QWizard.WizardButton.NextButton).isEnabled()
    screenshot(w, "wizard_solve")
    next_page(qtbot, w)
    assert w.currentPage() is w.accept_page
    assert "v3" in w.accept_page.text.text() and "left_forearm" in w.accept_page.text.text()
    screenshot(w, "wizard_accept")
    got = []
    w.calibrated.connect(got.append)
    qtbot.mouseClick(w.button(QWizard.WizardButton.FinishButton), Qt.MouseButton.LeftButton)
    assert got and got[0]["version"] == 3
    assert w.button(QWizard.WizardButton.FinishButton).text() == "Accept"


def test_wizard_failure_is_said_and_blocks_accept(qtbot):
    w, client = make_wizard(qtbot, method="pose")
    assert w.method_page.method == "pose"
    next_page(qtbot, w)
    assert "N-pose" in w.guidance_page.text.text()
    next_page(qtbot, w)
    jid, cmd = wait_job(qtbot, client, "calibrate")
    assert cmd.method == "pose" and cmd.from_t is None
    client.fail(jid, f"{SESSION}: has no still window (every tracker turning slower than "
                     "0.2 rad/s for 1 s) for the pose method")
    qtbot.waitUntil(lambda: w.solve_page.error is not None, timeout=2000)
    assert "no still window" in w.solve_page.state.text()
    assert not w.button(QWizard.WizardButton.NextButton).isEnabled()
    assert w.solve_page.retry.isEnabled()
    # back, another method, solve again
    qtbot.mouseClick(w.button(QWizard.WizardButton.BackButton), Qt.MouseButton.LeftButton)
    qtbot.mouseClick(w.button(QWizard.WizardButton.BackButton), Qt.MouseButton.LeftButton)
    w.method_page.buttons["motion"].setChecked(True)
    next_page(qtbot, w)
    next_page(qtbot, w)
    qtbot.waitUntil(lambda: client.last_job("calibrate")[1].method == "motion", timeout=2000)
    jid2, _ = client.last_job("calibrate")
    client.finish(jid2, {"outcome": outcome(4, method="motion", bad=None)})
    qtbot.waitUntil(lambda: w.solve_page.outcome is not None, timeout=2000)
    assert w.solve_page.counters.states[1] == "enough"
    assert "still samples" in w.solve_page.counters.tiles[1].text()


def _window(qtbot, tmp_path, client):
    bridge = EngineBridge("/nonexistent", connect=FakeConnector(client))
    settings = QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)
    w = MainWindow(bridge, settings, sessions_root=str(tmp_path))
    qtbot.addWidget(w)
    w.resize(1280, 720)
    w.show()
    qtbot.waitUntil(lambda: bridge.connected, timeout=5000)
    return w


def test_recalibrate_now_and_drift_advice_on_the_cards(qtbot, tmp_path):
    link = m.LinkStateEvent(connected=True, port="/dev/ttyACM0", protocol="binary")
    client = JobClient(state(link=link))
    w = _window(qtbot, tmp_path, client)
    client.push(m.TrackerStatusEvent(statuses=statuses(), summary="9/9 trackers, 100 Hz",
                                     t_ns=time.time_ns())).join()
    qtbot.waitUntil(lambda: len(w.trackers.cards) == 9, timeout=2000)
    assert not w.trackers.recalibrate_button.isEnabled()  # no take
    take = str(tmp_path / "take1")
    client.push(m.RecordingStateEvent(recording=True, session_dir=take, elapsed_s=12.0,
                                      samples=9000)).join()
    qtbot.waitUntil(lambda: w.trackers.recalibrate_button.isEnabled(), timeout=2000)
    w.recalibrate.hold_s = 1
    qtbot.mouseClick(w.trackers.recalibrate_button, Qt.MouseButton.LeftButton)
    assert "hold an N-pose still" in w.trackers.notice.text()
    jid, cmd = wait_job(qtbot, client, "calibrate", timeout=4000)
    assert cmd.session == take and cmd.method == "pose"
    assert 12.0 <= float(cmd.from_t) < 14.0  # the moment of the click, not after the countdown
    client.finish(jid, {"outcome": outcome(2, method="pose", bad="right_shin")})
    qtbot.waitUntil(lambda: w.trackers.cards[9].advice_status == "fail", timeout=2000)
    assert "v2 (pose)" in w.trackers.cards[1].advice.text()
    assert w.trackers.cards[1].advice_status == "pass"
    assert "camera" in w.trackers.cards[9].advice.toolTip()
    assert "recalibrated: v2" in w.trackers.notice.text()
    assert w.trackers.notice_status == "fail"  # the worst tracker

    report = {"status": "recalibrate", "trackers": {
        seg: {"tracker_id": i, "status": "recalibrate" if seg == "left_forearm" else "ok",
              "since_s": 45.0, "residual_deg": 14.2, "version": 2,
              "suggestion": "left_forearm: the mounting moved by 14° — recalibrate (N-pose)"
              if seg == "left_forearm" else "", "windows": 6}
        for i, seg in enumerate(("pelvis", "left_upper_arm", "right_upper_arm", "left_forearm",
                                 "right_forearm", "left_thigh", "right_thigh", "left_shin",
                                 "right_shin"), start=1)}}
    qtbot.mouseClick(w.trackers.check_button, Qt.MouseButton.LeftButton)
    jid, cmd = wait_job(qtbot, client, "check_calibration")
    assert cmd.session == take
    client.finish(jid, {"lines": [], "status": "recalibrate", "report": report})
    qtbot.waitUntil(lambda: w.trackers.cards[4].advice_status == "recalibrate", timeout=2000)
    card = w.trackers.cards[4]
    assert "from 45 s" in card.advice.text() and "mounting moved" in card.advice.toolTip()
    assert w.trackers.cards[1].advice_status == "ok"
    assert "drift monitor: recalibrate" in w.trackers.notice.text()
    screenshot(w, "trackers_calibration")
    # a failed check says why, without the session folder in front
    qtbot.mouseClick(w.trackers.check_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(client.sent("check_calibration")) == 2, timeout=2000)
    jid2, _ = client.last_job("check_calibration")
    assert jid2 != jid
    client.fail(jid2, f"{take}: has no calibration version")
    qtbot.waitUntil(lambda: "drift check failed" in w.trackers.notice.text(), timeout=2000)
    assert w.trackers.notice.text().endswith("has no calibration version")
    assert take not in w.trackers.notice.text()
    # the wizard opens on the take from the tracker panel
    qtbot.mouseClick(w.trackers.calibrate_button, Qt.MouseButton.LeftButton)
    assert w.wizard is not None and w.wizard.session_dir == take
    w.wizard.method_page.buttons["pose"].click()
    assert w.settings.value("calibration/method") == "pose"
    w.wizard.close()
    w.close()
