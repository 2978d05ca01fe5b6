"""Playback against a fake engine and a pose.npz written here: the timeline draws markers,
gaps and calibration versions; scrubbing (mouse, keys, the plot cursor) moves the skeleton and
the plots together; play advances; "Open in Rerun" queues write_rerun; a missing result is
said in words; the OpenGL view under Xvfb (skipped without it), never offscreen."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QSettings, Qt

from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.body.topology import PARENTS
from roshi_studio.qt_jobs import JobWatcher
from roshi_studio.qt_playback import PlaybackView, gl_available, load_pose_track
from tests.studio.conftest import ARTIFACTS, REPO, screenshot
from tests.studio.job_fakes import job_bridge, wait_job

T0 = 1_700_000_000_000_000_000
FPS = 30
N = 150  # 5 s


def write_pose(session: Path, method: str = "imu-naive", n: int = N) -> Path:
    """A stick figure walking along world x (Z up), as pose/<method>/pose.npz."""
    sk = default_skeleton()
    rest = np.zeros((22, 3))
    for j in range(1, 22):
        rest[j] = rest[PARENTS[j]] + sk.offsets_m[j]
    # body frame (x left, y up, z forward) → world (forward = +x, up = +z, left = +y)
    R_world_body = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], float)
    t = np.arange(n) / FPS
    joints = np.einsum("ij,nj->ni", R_world_body, rest)[None].repeat(n, 0)
    joints[:, :, 0] += 1.2 * t[:, None]
    joints[:, :, 2] += 0.95 + 0.02 * np.sin(2 * np.pi * t)[:, None]
    for j, s in ((7, 1.0), (10, 1.0), (8, -1.0), (11, -1.0)):  # ankles/feet swing
        joints[:, j, 0] += s * 0.15 * np.sin(2 * np.pi * t)
    contacts = np.zeros((n, 21), np.float32)
    contacts[:, 9] = (np.sin(2 * np.pi * t) < 0).astype(np.float32)
    contacts[:, 10] = 1.0 - contacts[:, 9]
    valid = np.ones(n, bool)
    valid[:3] = False
    out = session / "pose" / method
    out.mkdir(parents=True, exist_ok=True)
    path = out / "pose.npz"
    np.savez(path, t_ns=(T0 + (t * 1e9).astype(np.int64)), joints_world=joints.astype(np.float32),
             contacts=contacts, valid=valid, body_quats=np.zeros((n, 21, 4), np.float32),
             method=np.array(method))
    return path


def entry_for(session: Path, methods=("imu-naive",)) -> dict:
    return {"path": str(session), "started_utc_ns": T0, "stopped_utc_ns": T0 + 6_000_000_000,
            "pose_methods": list(methods),
            "calibrations": [{"version": 1, "method": "vision", "applies_from_utc_ns": T0,
                              "status": "pass"},
                             {"version": 2, "method": "pose",
                              "applies_from_utc_ns": T0 + 3_000_000_000, "status": "warn"}]}


INFO = {"path": "", "duration_s": 6.0,
        "markers": [{"t_utc_ns": T0 + 1_000_000_000, "label": "walk"},
                    {"t_utc_ns": T0 + 4_000_000_000, "label": "turn"}],
        "trackers": {"left_shin": {"gaps": [[T0 + 2_000_000_000, T0 + 2_500_000_000]]},
                     "pelvis": {"gaps": []}}}


def make_view(qtbot, tmp_path):
    bridge, client = job_bridge(qtbot)
    settings = QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)
    view = PlaybackView(JobWatcher(bridge), settings)
    qtbot.addWidget(view)
    view.resize(940, 600)
    view.show()
    return view, client, settings


def test_load_pose_track_reads_arrays_without_pickles(tmp_path):
    write_pose(tmp_path)
    tr = load_pose_track(str(tmp_path), "imu-naive")
    assert tr.num_frames == N and tr.joints_world.shape == (N, 22, 3)
    assert tr.frame_at(T0 - 1) == 0 and tr.frame_at(T0 + 10**12) == N - 1
    assert tr.frame_at(int(tr.t_ns[40]) + 1) == 40
    bad = tmp_path / "pose" / "bad"
    bad.mkdir()
    np.savez(bad / "pose.npz", t_ns=np.arange(3), joints_world=np.zeros((3, 5, 3)))
    with pytest.raises(ValueError, match="joints_world"):
        load_pose_track(str(tmp_path), "bad")


def test_scrub_moves_skeleton_plots_and_timeline_together(qtbot, tmp_path):
    session = tmp_path / "take"
    write_pose(session)
    view, client, settings = make_view(qtbot, tmp_path)
    view.load(entry_for(session), dict(INFO, path=str(session)))
    tl = view.timeline
    assert [label for _, label in tl.markers] == ["walk", "turn"]
    assert tl.gaps == [(T0 + 2_000_000_000, T0 + 2_500_000_000, "left_shin")]
    assert [c["version"] for c in tl.calibrations] == [1, 2]
    assert tl.processed is not None and view.track is not None
    assert view.frame == 0 and view.time_label.text().strip().startswith("0.00")
    tip = tl.describe(tl.x_of(T0 + 2_200_000_000))
    assert "calibration v1 (vision, pass)" in tip and "gap: left shin, 0.50 s" in tip
    assert "marker: turn" in tl.describe(tl.x_of(T0 + 4_000_000_000))
    assert "v2 (pose, warn)" in tl.describe(tl.x_of(T0 + 4_000_000_000))
    # mouse on the timeline at 50 %
    x = int(tl.x_of(T0 + 3_000_000_000))
    qtbot.mouseClick(tl, Qt.MouseButton.LeftButton, pos=QPoint(x, 40))
    assert abs(view.t_ns - (T0 + 3_000_000_000)) < 60_000_000
    k = view.frame
    assert abs(k - 90) <= 2
    assert abs(view.plots.cursor_value() - 3.0) < 0.06
    # keys: one frame, one second, markers
    view.activateWindow()
    qtbot.waitUntil(view.isActiveWindow, timeout=2000)
    tl.setFocus()
    qtbot.keyClick(tl, Qt.Key.Key_Right)
    assert view.frame == k + 1
    qtbot.keyClick(tl, Qt.Key.Key_Left, Qt.KeyboardModifier.ShiftModifier)
    assert abs(view.frame - (k + 1 - 30)) <= 1
    qtbot.keyClick(tl, Qt.Key.Key_BracketRight)
    assert view.t_ns == T0 + 4_000_000_000  # the next marker after ~2 s is "turn"
    qtbot.keyClick(tl, Qt.Key.Key_BracketLeft)
    assert view.t_ns == T0 + 1_000_000_000
    qtbot.keyClick(tl, Qt.Key.Key_End)
    assert view.t_ns == view.t1_ns and view.frame == N - 1  # past the processed end: last
    # the plot cursor drives the rest
    view.plots.cursors[0].setValue(2.0)
    assert abs(view.t_ns - (T0 + 2_000_000_000)) < 1_000_000 and abs(view.frame - 60) <= 1
    # play
    view.set_time(T0)
    qtbot.keyClick(tl, Qt.Key.Key_K)
    assert view.playing
    qtbot.waitUntil(lambda: view.t_ns > T0 + 300_000_000, timeout=5000)
    qtbot.keyClick(tl, Qt.Key.Key_K)
    assert not view.playing
    paints = view.skeleton.paints
    view.set_time(T0 + 1_500_000_000)
    qtbot.waitUntil(lambda: view.skeleton.paints > paints, timeout=2000)
    screenshot(view, "playback")


def test_open_in_rerun_queues_write_rerun(qtbot, tmp_path):
    session = tmp_path / "take"
    write_pose(session)
    view, client, _ = make_view(qtbot, tmp_path)
    view.load(entry_for(session), None)
    view.rerun_spawn = False
    got = []
    view.rerun_written.connect(got.append)
    qtbot.mouseClick(view.rerun_button, Qt.MouseButton.LeftButton)
    jid, cmd = wait_job(qtbot, client, "write_rerun")
    assert cmd.session == str(session) and cmd.spawn is False
    assert not view.rerun_button.isEnabled()
    client.finish(jid, {"path": str(session / "viz" / "session.rrd")})
    qtbot.waitUntil(lambda: got == [str(session / "viz" / "session.rrd")], timeout=2000)
    assert view.rerun_button.isEnabled()


def test_unprocessed_session_says_so_and_method_choice_persists(qtbot, tmp_path):
    session = tmp_path / "take"
    view, _, settings = make_view(qtbot, tmp_path)
    view.load(entry_for(session, methods=()), dict(INFO, path=str(session)))
    assert view.track is None and "process the session" in view.skeleton.note
    assert not view.method.isEnabled()
    view.set_time(T0 + 2_000_000_000)  # the timeline still scrubs
    assert view.timeline.position_ns == T0 + 2_000_000_000
    write_pose(session, "imu-naive")
    write_pose(session, "imu-root", n=60)
    view.load(entry_for(session, methods=("imu-naive", "imu-root")), None)
    view.method.setCurrentText("imu-root")
    assert view.track.method == "imu-root" and view.track.num_frames == 60
    assert settings.value("playback/method") == "imu-root"
    view.load(entry_for(session, methods=("imu-naive", "imu-root")), None)
    assert view.method.currentText() == "imu-root"  # remembered


def test_gl_view_is_refused_offscreen_without_crashing(qtbot, tmp_path):
    view, _, _ = make_view(qtbot, tmp_path)
    ok, why = gl_available()
    assert not ok and "offscreen" in why
    assert not view.gl_check.isEnabled() and "offscreen" in view.gl_check.toolTip()
    view.set_gl(True)
    assert view.gl_view is None and view.skeleton.isVisible()


GL_SCRIPT = r"""
import sys
from pathlib import Path
from PySide6.QtCore import QSettings
from PySide6.QtWidgets import QApplication
app = QApplication([])
from roshi_studio.qt_jobs import JobWatcher
from roshi_studio.qt_playback import PlaybackView, gl_available
from tests.studio.fakes import FakeConnector
from tests.studio.job_fakes import JobClient
from tests.studio.test_playback import T0, entry_for, write_pose
from roshi_studio.qt_bridge import EngineBridge
session = Path(sys.argv[1])
write_pose(session)
print("gl", gl_available())
bridge = EngineBridge("/x", connect=FakeConnector(JobClient()))
view = PlaybackView(JobWatcher(bridge), QSettings(sys.argv[3], QSettings.Format.IniFormat))
view.resize(940, 600)
view.show()
view.load(entry_for(session), None)
view.gl_check.setChecked(True)
view.set_time(T0 + 2_000_000_000)
for _ in range(50):
    app.processEvents()
img = view.gl_view.view.grabFramebuffer()
img.save(sys.argv[2])
colours = {img.pixel(x, y) for x in range(0, img.width(), 7) for y in range(0, img.height(), 7)}
print("colours", len(colours), img.width(), img.height())
"""


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="no Xvfb (xvfb-run) on this "
                    "machine: the OpenGL view is only tested under an X server")
def test_gl_view_under_xvfb(tmp_path):
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    out = ARTIFACTS / "playback_gl.png"
    env = dict(os.environ, PYTHONPATH=str(REPO), QT_QPA_PLATFORM="xcb")
    r = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1280x800x24", sys.executable, "-c",
                        GL_SCRIPT, str(tmp_path / "take"), str(out), str(tmp_path / "s.ini")],
                       capture_output=True, text=True, timeout=90, cwd=str(REPO), env=env)
    if "could not connect to display" in r.stderr or "xcb" in r.stderr and r.returncode:
        pytest.skip(f"no usable X display under xvfb-run: {r.stderr.strip()[-200:]}")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "gl (True, '')" in r.stdout
    n = int(r.stdout.split("colours", 1)[1].split()[0])
    assert n > 3, r.stdout  # grid, bones and joints drawn, not a blank frame
    assert out.is_file()


def test_studio_opened_on_a_session_plays_it(qtbot, tmp_path):
    from roshi_studio.app import build_parser
    from roshi_studio.qt_bridge import EngineBridge
    from roshi_studio.qt_main_window import MainWindow
    from tests.studio.fakes import FakeConnector, state
    from tests.studio.job_fakes import JobClient

    args = build_parser().parse_args(["--session", str(tmp_path / "take")])
    assert args.session == str(tmp_path / "take")
    session = tmp_path / "take"
    write_pose(session)
    client = JobClient(state())
    client.answers["list_sessions"] = {"root": str(tmp_path),
                                       "sessions": [dict(entry_for(session), id="1",
                                                         state="closed")]}
    client.answers["session_info"] = dict(INFO, path=str(session))
    bridge = EngineBridge("/nonexistent", connect=FakeConnector(client))
    settings = QSettings(str(tmp_path / "studio.ini"), QSettings.Format.IniFormat)
    w = MainWindow(bridge, settings, sessions_root=str(tmp_path), open_session=str(session))
    qtbot.addWidget(w)
    w.resize(1280, 720)
    w.show()
    qtbot.waitUntil(lambda: w.tabs.currentWidget() is w.playback, timeout=5000)
    assert w.sessions.selected_path() == str(session)
    assert w.playback.session == str(session) and w.playback.track is not None
    qtbot.waitUntil(lambda: len(w.playback.timeline.markers) == 2, timeout=3000)
    screenshot(w, "playback_window")
    w.close()


HIDPI_SCRIPT = r"""
import sys, time
from pathlib import Path
from PySide6.QtCore import QSettings
from roshi_studio.app import make_application
from roshi_studio.qt_bridge import EngineBridge
from roshi_studio.qt_main_window import MainWindow
from tests.studio.fakes import FakeConnector, state
from tests.studio.job_fakes import JobClient, outcome
from tests.studio.test_playback import INFO, entry_for, write_pose

app = make_application()
session = Path(sys.argv[3])
write_pose(session)
client = JobClient(state())
client.answers["session_info"] = dict(INFO, path=str(session))
bridge = EngineBridge("/nonexistent", connect=FakeConnector(client))
w = MainWindow(bridge, QSettings(sys.argv[2], QSettings.Format.IniFormat), sessions_root="/tmp")
w.resize(1280, 720)
w.show()
end = time.monotonic() + 10
while not bridge.connected and time.monotonic() < end:
    app.processEvents(); time.sleep(0.01)
w.sessions.entries = [entry_for(session)]
w.open_playback(str(session))
wiz = w.open_wizard(str(session))
wiz.solve_page.table.show_outcome(outcome())
for _ in range(40):
    app.processEvents(); time.sleep(0.01)
pix = w.grab()
assert pix.save(sys.argv[1])
wpix = wiz.grab()
assert wpix.save(sys.argv[1].replace(".png", "_wizard.png"))
print(app.primaryScreen().devicePixelRatio(), pix.devicePixelRatio(), pix.width(), pix.height(),
      w.playback.track.num_frames, wpix.devicePixelRatio())
wiz.close()
w.close()
"""


def test_playback_and_wizard_render_on_a_hidpi_screen(tmp_path):
    from tests.studio.conftest import offscreen_platform
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    out = ARTIFACTS / "hidpi_playback.png"
    env = dict(os.environ, PYTHONPATH=str(REPO),
               QT_QPA_PLATFORM=offscreen_platform(2560, 1440), QT_SCALE_FACTOR="2")
    r = subprocess.run([sys.executable, "-c", HIDPI_SCRIPT, str(out), str(tmp_path / "s.ini"),
                        str(tmp_path / "take")], capture_output=True, text=True, timeout=90,
                       cwd=str(REPO), env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    screen_dpr, pix_dpr, w, h, frames, wiz_dpr = r.stdout.split()
    assert float(screen_dpr) == float(pix_dpr) == float(wiz_dpr) == 2.0
    assert (int(w), int(h)) == (2560, 1440) and int(frames) == N
