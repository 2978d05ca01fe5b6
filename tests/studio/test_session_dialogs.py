"""The edit dialog (markers renamed/moved/deleted with edit_marker; trim and split as jobs) and
the export dialog (formats, default paths, the export job, retarget with the robot-readiness
report) against a fake engine."""

from __future__ import annotations

from PySide6.QtCore import QSettings, Qt

from roshi_engine.export import FORMATS
from roshi_studio.qt_export import ExportDialog
from roshi_studio.qt_jobs import JobWatcher
from roshi_studio.qt_session_edit import SessionEditDialog
from tests.studio.conftest import screenshot
from tests.studio.job_fakes import job_bridge, wait_job

T0 = 1_700_000_000_000_000_000
ENTRY = {"path": "/data/day/take3", "started_utc_ns": T0, "stopped_utc_ns": T0 + 60_000_000_000,
         "pose_methods": ["imu-naive", "roshi"], "calibrations": []}
INFO = {"path": ENTRY["path"], "markers": [{"t_utc_ns": T0 + 10_000_000_000, "label": "walk"},
                                           {"t_utc_ns": T0 + 35_500_000_000, "label": "jump"}]}


def test_markers_trim_and_split(qtbot):
    bridge, client = job_bridge(qtbot)
    client.answers["session_info"] = INFO
    client.answers["edit_marker"] = {"kind": "marker_edit"}
    d = SessionEditDialog(bridge, JobWatcher(bridge), ENTRY, INFO)
    qtbot.addWidget(d)
    d.show()
    assert d.marker_table.rowCount() == 2
    assert d.marker_table.item(1, 0).text() == "35.50"
    assert "up to 3 new sessions take3_part01" in d.split_label.text()
    assert not d.rename_button.isEnabled()
    screenshot(d, "session_edit")
    d.marker_table.selectRow(1)
    assert d.label_edit.text() == "jump" and abs(d.time_edit.value() - 35.5) < 1e-9
    d.label_edit.setText("long jump")
    changed = []
    d.sessions_changed.connect(lambda: changed.append(1))
    qtbot.mouseClick(d.rename_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: bool(client.sent("edit_marker")), timeout=2000)
    cmd = client.sent("edit_marker")[0]
    assert (cmd.session, cmd.target_t_utc_ns, cmd.new_label, cmd.new_at, cmd.delete) == \
        (ENTRY["path"], T0 + 35_500_000_000, "long jump", None, False)
    qtbot.waitUntil(lambda: bool(changed) and d.shown == 2, timeout=2000)  # re-read
    d.marker_table.selectRow(0)
    d.time_edit.setValue(12.25)
    qtbot.mouseClick(d.move_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(client.sent("edit_marker")) == 2, timeout=2000)
    assert client.sent("edit_marker")[1].new_at == "12.250"
    qtbot.waitUntil(lambda: d.shown == 3, timeout=2000)
    d.marker_table.selectRow(0)
    qtbot.mouseClick(d.delete_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(client.sent("edit_marker")) == 3, timeout=2000)
    assert client.sent("edit_marker")[2].delete
    qtbot.waitUntil(lambda: d.shown == 4, timeout=2000)
    client.failures["edit_marker"] = "/data/day/take3: no marker at 1 ns"
    d.marker_table.selectRow(0)
    qtbot.mouseClick(d.delete_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: "could not edit" in d.status.text(), timeout=2000)

    d.trim_from.setValue(10.0)
    d.trim_to.setValue(35.5)
    qtbot.mouseClick(d.trim_button, Qt.MouseButton.LeftButton)
    jid, cmd = wait_job(qtbot, client, "trim_session")
    assert (cmd.session, cmd.out, cmd.from_t, cmd.to_t) == \
        (ENTRY["path"], "/data/day/take3-trim", "10.000", "35.500")
    n = len(changed)
    client.finish(jid, {"path": "/data/day/take3-trim"})
    qtbot.waitUntil(lambda: len(changed) > n, timeout=2000)
    assert "take3-trim" in d.status.text()
    d.trim_to.setValue(5.0)
    qtbot.mouseClick(d.trim_button, Qt.MouseButton.LeftButton)
    assert "after the start" in d.status.text()  # refused in the dialog, nothing sent
    assert len(client.sent("trim_session")) == 1

    qtbot.mouseClick(d.split_button, Qt.MouseButton.LeftButton)
    jid, cmd = wait_job(qtbot, client, "split_session")
    assert (cmd.session, cmd.out_root, cmd.at) == (ENTRY["path"], "/data/day", ())
    client.finish(jid, {"paths": ["/data/day/take3_part01", "/data/day/take3_part02"]})
    qtbot.waitUntil(lambda: "2 new sessions" in d.status.text(), timeout=2000)


REPORT = {"format": "roshi-robot-readiness", "robot": "unitree_g1", "num_frames": 900,
          "fps": 30.0, "duration_s": 30.0, "pass": False, "failures": [],
          "segments": [{"label": "walk", "start_s": 0.0, "end_s": 20.0, "pass": True,
                        "failures": []},
                       {"label": "jump", "start_s": 20.0, "end_s": 30.0, "pass": False,
                        "failures": ["joint speed 1.8× the limit (left_knee)"]}]}


def test_export_and_retarget(qtbot, tmp_path):
    bridge, client = job_bridge(qtbot)
    settings = QSettings(str(tmp_path / "s.ini"), QSettings.Format.IniFormat)
    d = ExportDialog(JobWatcher(bridge), ENTRY, settings)
    qtbot.addWidget(d)
    d.show()
    assert [d.format.itemText(i) for i in range(d.format.count())] == list(FORMATS)
    assert d.out.text() == "/data/day/take3/exports/pose.npz"
    d.method.setCurrentText("roshi")
    d.format.setCurrentText("bvh")
    assert d.out.text() == "/data/day/take3/exports/roshi.bvh"
    d.fps.setValue(60.0)
    got = []
    d.exported.connect(got.append)
    qtbot.mouseClick(d.export_button, Qt.MouseButton.LeftButton)
    jid, cmd = wait_job(qtbot, client, "export")
    assert (cmd.session, cmd.format, cmd.out, cmd.fps, cmd.method) == \
        (ENTRY["path"], "bvh", "/data/day/take3/exports/roshi.bvh", 60.0, "roshi")
    client.finish(jid, {"path": "/data/day/take3/exports/roshi.bvh"})
    qtbot.waitUntil(lambda: bool(got), timeout=2000)
    assert settings.value("export/format") == "bvh"
    assert float(settings.value("export/fps")) == 60.0

    qtbot.mouseClick(d.retarget_button, Qt.MouseButton.LeftButton)
    jid, cmd = wait_job(qtbot, client, "retarget")
    assert (cmd.robot, cmd.out, cmd.robot_model) == \
        ("unitree_g1", "/data/day/take3/retarget/unitree_g1.csv", None)
    client.finish(jid, {"report": REPORT, "files": {}})
    qtbot.waitUntil(lambda: d.readiness.report is not None, timeout=2000)
    assert d.readiness.verdict.text().startswith("\u2715 FAIL")
    assert "1/2 segments pass" in d.readiness.verdict.text()
    assert d.readiness.table.rowCount() == 2
    assert "left_knee" in d.readiness.table.item(1, 2).text()
    assert '"robot": "unitree_g1"' in d.readiness.json.toPlainText()
    screenshot(d, "export_dialog")
    qtbot.mouseClick(d.retarget_button, Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: len(client.sent("retarget")) == 2, timeout=2000)
    jid, _ = client.last_job("retarget")
    client.fail(jid, "mujoco_menagerie: could not provide unitree_g1 (offline)")
    qtbot.waitUntil(lambda: "retarget failed" in d.status.text(), timeout=2000)
    # a new dialog starts from the saved choices
    d2 = ExportDialog(JobWatcher(bridge), dict(ENTRY, pose_methods=[]), settings)
    qtbot.addWidget(d2)
    assert d2.format.currentText() == "bvh" and d2.fps.value() == 60.0
    assert d2.method.count() == 1  # only "latest result": nothing processed
