"""The jobs panel and JobWatcher against a fake engine: rows with state, progress and cancel;
callbacks when a job ends (also when its events overtake the reply); jobs lost with the
engine; processing queued from the session browser, one job per selected session."""

from __future__ import annotations

from PySide6.QtCore import QSettings, Qt

from roshi_engine.service import messages as m
from roshi_studio.qt_bridge import EngineBridge
from roshi_studio.qt_jobs import LOST_MESSAGE, JobsPanel, JobWatcher
from roshi_studio.qt_main_window import MainWindow
from tests.studio.conftest import screenshot
from tests.studio.fakes import FakeConnector, state
from tests.studio.job_fakes import JobClient, job_bridge, wait_job


def make_panel(qtbot, client=None, *more):
    bridge, client = job_bridge(qtbot, client, *more)
    watcher = JobWatcher(bridge)
    panel = JobsPanel(watcher)
    qtbot.addWidget(panel)
    panel.resize(900, 400)
    panel.show()
    return panel, watcher, client


def test_rows_show_state_progress_and_end(qtbot):
    panel, watcher, client = make_panel(qtbot)
    done, failed = [], []
    watcher.submit(m.Process(sessions=("/data/take1",), method="imu-naive"),
                   on_done=done.append, on_failed=failed.append)
    jid, cmd = wait_job(qtbot, client, "process")
    qtbot.waitUntil(lambda: panel.row_of(jid) is not None, timeout=2000)
    row = panel.row_of(jid)
    assert panel.table.item(row, 1).text() == "process"
    assert panel.table.item(row, 2).text() == "take1"
    assert "queued" in panel.table.item(row, 3).text()
    client.progress(jid, 0.4, "sampling")
    qtbot.waitUntil(lambda: "running" in panel.table.item(row, 3).text(), timeout=2000)
    bar = panel.table.cellWidget(row, 4)
    assert bar.value() == 400 and panel.table.item(row, 5).text() == "sampling"
    client.progress(jid, None, "loading")
    qtbot.waitUntil(lambda: bar.maximum() == 0, timeout=2000)  # busy: no fraction known
    assert panel.table.cellWidget(row, 6).isEnabled()
    assert not done
    client.finish(jid, {"outcomes": [{"session": "/data/take1", "status": "done"}]})
    qtbot.waitUntil(lambda: len(done) == 1, timeout=2000)
    assert done[0].state == "done" and not failed
    assert "\u2713 done" == panel.table.item(row, 3).text()
    assert bar.value() == bar.maximum() == 1000
    assert not panel.table.cellWidget(row, 6).isEnabled()  # nothing left to cancel
    panel.table.selectRow(row)
    assert "outcomes" in panel.details.toPlainText() and "imu-naive" in \
        panel.details.toPlainText()
    assert "1 done" in panel.summary.text()


def test_job_that_ends_before_its_reply_still_settles(qtbot):
    client = JobClient(state())
    client.auto["export"] = {"path": "/tmp/x.npz"}  # done before the engine replies
    panel, watcher, client = make_panel(qtbot, client)
    done = []
    watcher.submit(m.Export(session="/data/take1", format="npz", out="/tmp/x.npz"),
                   on_done=done.append)
    qtbot.waitUntil(lambda: len(done) == 1, timeout=3000)
    assert done[0].result == {"path": "/tmp/x.npz"}
    qtbot.wait(100)
    assert len(done) == 1  # called once


def test_cancel_button_cancels_and_reports(qtbot):
    panel, watcher, client = make_panel(qtbot)
    failed = []
    watcher.submit(m.Process(sessions=("/a", "/b"), method="roshi"), on_failed=failed.append)
    jid, _ = wait_job(qtbot, client, "process")
    qtbot.waitUntil(lambda: panel.row_of(jid) is not None, timeout=2000)
    row = panel.row_of(jid)
    assert panel.table.item(row, 2).text() == "2 sessions"
    qtbot.mouseClick(panel.table.cellWidget(row, 6), Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: bool(client.sent("cancel_job")), timeout=2000)
    assert client.sent("cancel_job")[0].job_id == jid
    qtbot.waitUntil(lambda: failed == ["cancelled"], timeout=2000)
    assert "cancelled" in panel.table.item(row, 3).text()
    panel.clear_finished()
    assert panel.table.rowCount() == 0 and panel.row_of(jid) is None


def test_failed_job_says_why_and_refused_command_reports(qtbot):
    panel, watcher, client = make_panel(qtbot)
    failed = []
    watcher.submit(m.Calibrate(session="/data/t"), on_failed=failed.append)
    jid, _ = wait_job(qtbot, client, "calibrate")
    client.fail(jid, "/data/t: has no still window for the pose method")
    qtbot.waitUntil(lambda: len(failed) == 1, timeout=2000)
    assert "still window" in failed[0]
    row = panel.row_of(jid)
    assert panel.table.item(row, 5).text() == "has no still window for the pose method"
    assert "\u2715 failed" == panel.table.item(row, 3).text()
    client.failures["trim_session"] = "field 'trim_session.out': is missing"
    watcher.submit(m.TrimSession(session="/data/t", out="/data/t2"), on_failed=failed.append)
    qtbot.waitUntil(lambda: len(failed) == 2, timeout=2000)
    assert "is missing" in failed[1]


def test_jobs_lost_with_the_engine_are_marked_so(qtbot):
    c1, c2 = JobClient(state()), JobClient(state(pid=5151))
    panel, watcher, _ = make_panel(qtbot, c1, c2)
    failed = []
    watcher.submit(m.Process(sessions=("/data/t",), method="roshi"), on_failed=failed.append)
    jid, _ = wait_job(qtbot, c1, "process")
    c1.progress(jid, 0.2, "sampling")
    qtbot.waitUntil(lambda: panel.row_of(jid) is not None
                    and "running" in panel.table.item(panel.row_of(jid), 3).text(),
                    timeout=2000)
    row = panel.row_of(jid)
    c1.die()
    qtbot.waitUntil(lambda: failed == [LOST_MESSAGE], timeout=5000)
    assert "engine was lost" in panel.table.item(row, 5).text()
    qtbot.waitUntil(lambda: watcher.bridge.connected, timeout=10000)
    # the new engine numbers from 1 again: its job 1 gets a new row
    watcher.submit(m.Process(sessions=("/data/u",), method="roshi"))
    jid2, _ = wait_job(qtbot, c2, "process")
    qtbot.waitUntil(lambda: panel.table.rowCount() == 2, timeout=2000)
    assert jid2 == jid == 1
    assert "engine was lost" in panel.table.item(1, 5).text()


def test_process_queued_from_the_browser_one_job_per_session(qtbot, tmp_path):
    client = JobClient(state())
    entries = [{"path": f"/data/day/take{i}", "id": str(i), "state": "closed", "live": False,
                "recording": False, "created_utc": "2024-05-01T10:00:00Z",
                "started_utc_ns": 1_700_000_000_000_000_000 + i, "stopped_utc_ns":
                1_700_000_010_000_000_000 + i, "duration_s": 10.0, "subject": None,
                "notes": "", "protocol": "binary", "n_trackers": 9, "error": None,
                "pose_methods": ["imu-naive"] if i == 0 else [],
                "calibrations": [{"version": 1, "method": "vision",
                                  "applies_from_utc_ns": 1, "status": "pass"}]}
               for i in range(3)]
    client.answers["list_sessions"] = {"root": "/data/day", "sessions": entries}
    client.answers["session_info"] = {"path": "/data/day/take0", "markers": [],
                                      "trackers": {}}
    bridge = EngineBridge("/nonexistent", connect=FakeConnector(client))
    settings = QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)
    w = MainWindow(bridge, settings, sessions_root="/data/day")
    qtbot.addWidget(w)
    w.resize(1280, 720)
    w.show()
    qtbot.waitUntil(lambda: bridge.connected, timeout=5000)
    w.tabs.setCurrentWidget(w.sessions)
    qtbot.waitUntil(lambda: len(w.sessions.entries) == 3, timeout=3000)
    assert w.sessions.table.item(0, 5).text() == "v1 vision \u2713 pass"
    assert w.sessions.table.item(0, 6).text() == "imu-naive"
    assert w.sessions.table.item(1, 6).text() == "\u2013"
    w.sessions.table.selectAll()
    assert w.sessions.process_button.text() == "Process 3 selected"
    w.sessions.method.setCurrentText("imu-root")
    qtbot.mouseClick(w.sessions.process_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(client.sent("process")) == 3, timeout=3000)
    sent = client.sent("process")
    assert [c.sessions for c in sent] == [(e["path"],) for e in entries]
    assert {c.method for c in sent} == {"imu-root"} and not any(c.force for c in sent)
    assert settings.value("process/method") == "imu-root"
    qtbot.waitUntil(lambda: w.jobs_panel.table.rowCount() == 3, timeout=3000)
    client.progress(1, 0.5, "sampling")
    qtbot.waitUntil(lambda: "\u25b6 50 %" in w.sessions.table.item(0, 6).text(), timeout=2000)
    assert "queued" in w.sessions.table.item(1, 6).text()
    assert "1 running, 2 queued" in w.jobs_label.text()
    client.finish(1, {"outcomes": []})
    client.fail(2, "no head trajectory in /data/day/take1")
    qtbot.waitUntil(lambda: "failed" in w.sessions.table.item(1, 6).text(), timeout=2000)
    w.tabs.setCurrentWidget(w.jobs_panel)
    w.jobs_panel.table.selectRow(1)
    screenshot(w, "jobs_panel")
    w.tabs.setCurrentWidget(w.sessions)
    w.sessions.force.setChecked(True)
    w.sessions.table.selectRow(2)
    qtbot.mouseClick(w.sessions.process_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(client.sent("process")) == 4, timeout=3000)
    assert client.sent("process")[3].force
    assert client.sent("process")[3].sessions == (entries[2]["path"],)
    w.close()
