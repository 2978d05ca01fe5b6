"""The studio's main window: connection bar, tabs (trackers, live view, sessions, playback,
jobs), recording controls, an engine banner, a status bar; settings (QSettings) and keyboard
shortcuts.

The workflows after a take are engine jobs (`qt_jobs.JobWatcher`): the calibration wizard
(`qt_wizard`), "Recalibrate now" and the drift check (results on the tracker cards), processing
one or many sessions from the browser, trimming/splitting/marker edits (`qt_session_edit`),
export and retarget (`qt_export`), playback and "Open in Rerun" (`qt_playback`).

Keyboard: Space start/stop recording, M marker, Ctrl+1…5 tabs, F5 refresh sessions, Ctrl+K
calibration wizard, Ctrl+R recalibrate now, Ctrl+P process the selected sessions, Ctrl+E export,
F1 the list of shortcuts, Ctrl+Q quit (the engine, and any take, keep running). Playback keys
are listed in `qt_playback`.
Settings kept: window geometry, the current tab, sessions root, last dongle port and protocol,
the process method, the calibration method, export format and fps, the playback method.
"""

from __future__ import annotations

import time
from pathlib import Path

from PySide6.QtCore import QByteArray, QSettings, Qt, QTimer
from PySide6.QtGui import QAction, QKeySequence
from PySide6.QtWidgets import (
    QLabel, QMainWindow, QMessageBox, QSplitter, QTabWidget, QVBoxLayout, QWidget,
)

from roshi_engine.service import messages as msg
from roshi_studio.display import OKABE_ITO, fmt_duration
from roshi_studio.qt_bridge import EngineBridge
from roshi_studio.qt_connection import ConnectionBar
from roshi_studio.qt_export import ExportDialog
from roshi_studio.qt_jobs import JobsPanel, JobWatcher, short_error
from roshi_studio.qt_live_view import LiveView
from roshi_studio.qt_playback import PlaybackView
from roshi_studio.qt_recording import RecordingPanel
from roshi_studio.qt_session_edit import SessionEditDialog
from roshi_studio.qt_sessions import SessionBrowser
from roshi_studio.qt_tracker_panel import TrackerPanel
from roshi_studio.qt_wizard import CalibrationWizard, RecalibrateNow, take_elapsed_s

DEFAULT_SIZE = (1280, 720)
"""First-run window size (px); everything fits at this size."""
SHORTCUTS = (
    ("Space", "start / stop recording"),
    ("M", "add a marker to the take"),
    ("Ctrl+1", "trackers"),
    ("Ctrl+2", "live view"),
    ("Ctrl+3", "sessions"),
    ("Ctrl+4", "playback"),
    ("Ctrl+5", "jobs"),
    ("F5", "refresh the session list"),
    ("Ctrl+K", "calibration wizard (selected session, else the take)"),
    ("Ctrl+R", "recalibrate now (during a take: hold an N-pose)"),
    ("Ctrl+P", "process the selected sessions"),
    ("Ctrl+E", "export / retarget the selected session"),
    ("K", "playback: play / pause (\u2190 \u2192 frame, Shift 1 s, [ ] markers)"),
    ("F1", "this list"),
    ("Ctrl+Q", "quit the studio (the engine and any take keep running)"),
)
"""Keyboard shortcuts (key, what it does), shown by F1."""


def default_sessions_root() -> str:
    """~/roshi-sessions."""
    return str(Path.home() / "roshi-sessions")


class MainWindow(QMainWindow):
    """The studio window around one `EngineBridge`.

    bridge: the engine connection (started by the window if not yet started).
    settings: where settings persist (default: QSettings("roshi", "studio")).
    sessions_root: overrides the saved sessions root (e.g. `--sessions-root`).
    open_session: a session folder to show once the engine answers (`--session`): selected
        under Sessions, and opened in Playback when it has processed motion.
    """

    def __init__(self, bridge: EngineBridge, settings: QSettings | None = None,
                 sessions_root: str | None = None, open_session: str | None = None) -> None:
        super().__init__()
        self.setWindowTitle("roshi studio")
        self.bridge = bridge
        self.settings = settings if settings is not None else QSettings("roshi", "studio")
        root = sessions_root or str(self.settings.value("sessions/root", "") or "") \
            or default_sessions_root()
        last_port = str(self.settings.value("link/last_port", "") or "")
        self._was_recording: msg.RecordingStateEvent | None = None

        # -- widgets ---------------------------------------------------------------------------
        self.banner = QLabel()
        self.banner.setObjectName("engine_banner")
        self.banner.setWordWrap(True)
        self.banner.setVisible(False)
        self.connection = ConnectionBar(bridge, last_port)
        proto = str(self.settings.value("link/protocol", "auto") or "auto")
        if self.connection.protocol.findText(proto) >= 0:
            self.connection.protocol.setCurrentText(proto)
        self.jobs = JobWatcher(bridge, self)
        self.trackers = TrackerPanel()
        self.live = LiveView()
        self.sessions = SessionBrowser(bridge, root)
        method = str(self.settings.value("process/method", "") or "")
        if self.sessions.method.findText(method) >= 0:
            self.sessions.method.setCurrentText(method)
        self.playback = PlaybackView(self.jobs, self.settings)
        self.jobs_panel = JobsPanel(self.jobs)
        self.recalibrate = RecalibrateNow(self.jobs, parent=self)
        self.wizard: CalibrationWizard | None = None
        self.edit_dialog: SessionEditDialog | None = None
        self.export_dialog: ExportDialog | None = None
        self._rec_mono: float | None = None
        self._open_session = open_session
        self.recording = RecordingPanel(bridge, root)
        self.recording.setMinimumWidth(300)
        self.recording.setMaximumWidth(420)
        self.tabs = QTabWidget()
        self.tabs.addTab(self.trackers, "Trackers")
        self.tabs.addTab(self.live, "Live view")
        self.tabs.addTab(self.sessions, "Sessions")
        self.tabs.addTab(self.playback, "Playback")
        self.tabs.addTab(self.jobs_panel, "Jobs")
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(self.tabs)
        split.addWidget(self.recording)
        split.setStretchFactor(0, 1)
        split.setStretchFactor(1, 0)
        split.setChildrenCollapsible(False)
        split.setSizes([940, 330])
        central = QWidget()
        lay = QVBoxLayout(central)
        lay.setContentsMargins(4, 2, 4, 2)
        lay.setSpacing(2)
        lay.addWidget(self.banner)
        lay.addWidget(self.connection)
        lay.addWidget(split, 1)
        self.setCentralWidget(central)
        self.engine_label = QLabel("engine: connecting\u2026")
        self.summary_label = QLabel("")
        self.jobs_label = QLabel("")
        self.jobs_label.setObjectName("jobs_status")
        self.jobs_label.setContentsMargins(0, 0, 12, 0)
        self.statusBar().addWidget(self.engine_label, 1)
        self.statusBar().addPermanentWidget(self.jobs_label)
        self.statusBar().addPermanentWidget(self.summary_label)

        # -- wiring ----------------------------------------------------------------------------
        b = bridge
        b.tracker_status.connect(self._on_tracker_status)
        b.live_samples.connect(lambda ev: self.live.on_live_samples(ev.quats, ev.arrival_ns))
        b.recording_state.connect(self._on_recording_state)
        b.link_state.connect(self._on_link_state)
        b.warning.connect(self.recording.on_warning)
        b.error.connect(self._on_error_event)
        b.engine_connected.connect(self._on_engine_connected)
        b.engine_lost.connect(self._on_engine_lost)
        b.engine_restored.connect(self._on_engine_restored)
        b.engine_status.connect(lambda text: self.engine_label.setText(f"engine: {text}"))
        self.trackers.identify_requested.connect(self._identify)
        self.trackers.reset_requested.connect(self._reset)
        for w in (self.recording, self.sessions, self.connection, self.playback,
                  self.jobs_panel):
            w.message.connect(self.show_message)
        self.trackers.calibrate_requested.connect(lambda: self.open_wizard(self._take_dir()))
        self.trackers.recalibrate_requested.connect(self.recalibrate_now)
        self.trackers.check_requested.connect(self.check_drift)
        self.recalibrate.countdown.connect(self._recalibrate_countdown)
        self.recalibrate.finished.connect(self._recalibrated)
        self.recalibrate.failed.connect(self._recalibrate_failed)
        self.sessions.process_requested.connect(self.process_sessions)
        self.sessions.method.currentTextChanged.connect(
            lambda m: self.settings.setValue("process/method", m))
        self.sessions.calibrate_requested.connect(self.open_wizard)
        self.sessions.edit_requested.connect(self.open_edit)
        self.sessions.export_requested.connect(self.open_export)
        self.sessions.play_requested.connect(self.open_playback)
        self.jobs.changed.connect(self._on_job)
        self.recording.root_changed.connect(self._set_root)
        self.sessions.root_changed.connect(self._set_root)
        self.connection.port_used.connect(self._port_used)
        self.connection.protocol.currentTextChanged.connect(
            lambda p: self.settings.setValue("link/protocol", p))
        self.tabs.currentChanged.connect(self._tab_changed)
        self._banner_timer = QTimer(self)
        self._banner_timer.setSingleShot(True)
        self._banner_timer.timeout.connect(lambda: self.banner.setVisible(False))
        self._make_actions()
        self._restore_geometry()
        self._show_banner("connecting to the engine\u2026", "#D8D8D8")
        self.tabs.setFocus()  # not a text field: Space and M work from the start
        if not bridge.started:
            bridge.start()
        # the widgets, Qt wrappers and imported modules live as long as the window: keep them out
        # of the cyclic GC's generations, so a collection never walks them (event-loop stalls)
        import gc
        gc.collect()
        gc.freeze()

    # -- actions ------------------------------------------------------------------------------
    def _make_actions(self) -> None:
        def action(text: str, key: str | QKeySequence, slot, menu) -> QAction:
            a = QAction(text, self)
            a.setShortcut(QKeySequence(key))
            a.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
            a.triggered.connect(slot)
            menu.addAction(a)
            self.addAction(a)
            return a

        mb = self.menuBar()
        m_file = mb.addMenu("&File")
        m_view = mb.addMenu("&View")
        m_rec = mb.addMenu("&Recording")
        m_session = mb.addMenu("&Session")
        m_help = mb.addMenu("&Help")
        self.record_action = action("Start / stop recording", "Space", self.recording.toggle,
                                    m_rec)
        self.marker_action = action("Add marker", "M", self.recording.add_marker, m_rec)
        for i, name in enumerate(("Trackers", "Live view", "Sessions", "Playback", "Jobs")):
            action(name, f"Ctrl+{i + 1}", lambda _=False, k=i: self.tabs.setCurrentIndex(k),
                   m_view)
        action("Refresh sessions", "F5", self._refresh_sessions, m_view)
        self.wizard_action = action("Calibrate\u2026", "Ctrl+K", self._wizard_shortcut,
                                    m_session)
        self.recalibrate_action = action("Recalibrate now", "Ctrl+R", self.recalibrate_now,
                                         m_session)
        action("Process selected sessions", "Ctrl+P", self.sessions.request_process, m_session)
        action("Export / retarget\u2026", "Ctrl+E",
               lambda: self.sessions._request(self.sessions.export_requested), m_session)
        action("Check drift", "", self.check_drift, m_session)
        self.stop_engine_action = QAction("Quit and stop the engine\u2026", self)
        self.stop_engine_action.triggered.connect(self._quit_and_stop_engine)
        m_file.addAction(self.stop_engine_action)
        action("Quit", "Ctrl+Q", self.close, m_file)
        action("Keyboard shortcuts", "F1", self._show_shortcuts, m_help)

    def _show_shortcuts(self) -> None:
        text = "\n".join(f"{k:<8}  {what}" for k, what in SHORTCUTS)
        QMessageBox.information(self, "Keyboard shortcuts", text)

    def _refresh_sessions(self) -> None:
        self.tabs.setCurrentWidget(self.sessions)
        self.sessions.refresh()

    def _quit_and_stop_engine(self) -> None:
        if self.recording.recording:
            ans = QMessageBox.question(
                self, "Stop the engine?",
                "A take is being recorded. Stopping the engine closes the take. Stop it?")
            if ans != QMessageBox.StandardButton.Yes:
                return
        self.bridge.shutdown_engine(self.close)

    def _identify(self, tracker_id: int) -> None:
        self.bridge.send(msg.Identify(tracker_id=tracker_id),
                         lambda r: self.show_message(f"tracker {tracker_id}: blinking"),
                         lambda e: self.show_message(f"identify tracker {tracker_id}: {e}"))

    def _reset(self, tracker_id: int) -> None:
        self.bridge.send(msg.ResetTracker(tracker_id=tracker_id),
                         lambda r: self.show_message(f"tracker {tracker_id}: fusion reset"),
                         lambda e: self.show_message(f"reset tracker {tracker_id}: {e}"))

    def show_message(self, text: str) -> None:
        """A one-line message in the status bar (10 s)."""
        self.statusBar().showMessage(text, 10000)

    # -- settings -----------------------------------------------------------------------------
    def _set_root(self, root: str) -> None:
        root = root.strip()
        if not root:
            return
        self.settings.setValue("sessions/root", root)
        if self.recording.root.text() != root:
            self.recording.root.setText(root)
        self.sessions.set_root(root)

    def _port_used(self, port: str) -> None:
        self.settings.setValue("link/last_port", port)

    def _tab_changed(self, index: int) -> None:
        self.settings.setValue("window/tab", index)
        if self.tabs.widget(index) is self.sessions and self.bridge.connected:
            self.sessions.refresh()

    def _restore_geometry(self) -> None:
        geo = self.settings.value("window/geometry")
        if isinstance(geo, QByteArray) and not geo.isEmpty():
            self.restoreGeometry(geo)
        else:
            self.resize(*DEFAULT_SIZE)
        try:
            tab = int(self.settings.value("window/tab", 0) or 0)
        except (TypeError, ValueError):
            tab = 0
        if 0 <= tab < self.tabs.count():
            self.tabs.setCurrentIndex(tab)

    def closeEvent(self, event) -> None:  # noqa: N802 - Qt API
        from PySide6.QtCore import QCoreApplication
        QCoreApplication.sendPostedEvents(self.bridge)  # replies already in (e.g. a port used)
        self.settings.setValue("window/geometry", self.saveGeometry())
        self.settings.setValue("sessions/root", self.recording.root.text())
        self.settings.sync()
        self.bridge.close()
        super().closeEvent(event)

    # -- engine events ------------------------------------------------------------------------
    def _show_banner(self, text: str, colour: str, hide_after_ms: int = 0) -> None:
        self.banner.setText(text)
        self.banner.setStyleSheet(f"background: {colour}; color: #000000; padding: 6px;"
                                  " font-weight: bold; border-radius: 3px;")
        self.banner.setVisible(True)
        if hide_after_ms:
            self._banner_timer.start(hide_after_ms)
        else:
            self._banner_timer.stop()

    def _set_engine_ok(self, ok: bool) -> None:
        self.recording.set_engine_ok(ok)
        self.connection.set_engine_ok(ok)
        self.trackers.set_stale(not ok)
        if not ok:
            self.trackers.set_commands_enabled(False, "the engine is not answering")
        self.live.set_stale(not ok)
        self.stop_engine_action.setEnabled(ok)

    def _open_requested_session(self) -> None:
        """`open_session`, once: list its root, select it, play it if processed."""
        path, self._open_session = self._open_session, None
        if not path:
            return
        def listed(entries: list) -> None:
            self.sessions.listed.disconnect(listed)
            if not self.sessions.select_path(path):
                self.show_message(f"{path} is not a session under {self.sessions.root.text()}")
                return
            if self.sessions.entry(path).get("pose_methods"):
                self.open_playback(path)

        self.sessions.listed.connect(listed)
        if self.tabs.currentWidget() is self.sessions:
            self.sessions.refresh()
        else:
            self.tabs.setCurrentWidget(self.sessions)  # refreshes the list

    def _on_engine_connected(self, state: dict) -> None:
        self._set_engine_ok(True)
        if not self.bridge.lost and not self._banner_timer.isActive():
            self.banner.setVisible(False)
        if self._open_session:
            self._open_requested_session()
        elif self.tabs.currentWidget() is self.sessions:
            self.sessions.refresh()

    def _on_engine_lost(self, reason: str) -> None:
        self._was_recording = self.recording.state if self.recording.recording else None
        self._set_engine_ok(False)
        self._show_banner(f"\u2715 Engine lost ({reason}). Restarting it\u2026 The values shown "
                          "are the last ones received.", OKABE_ITO["vermillion"])

    def _on_engine_restored(self, state: dict) -> None:
        pid = (state.get("engine") or {}).get("pid", "?")
        self._show_banner(f"\u2713 Engine restored (pid {pid}).", OKABE_ITO["bluish_green"],
                          hide_after_ms=5000)
        was, self._was_recording = self._was_recording, None
        rec = state.get("recording") or {}
        if was is not None and not rec.get("recording"):
            self.recording.add_warning(
                "error", f"the engine stopped during the take: {was.session_dir} ends at "
                f"{fmt_duration(was.elapsed_s)} and is recovered when opened")

    def _on_tracker_status(self, ev: msg.TrackerStatusEvent) -> None:
        self.trackers.set_statuses(ev.statuses, ev.summary)
        self.live.on_tracker_status(ev.statuses, ev.t_ns)
        self.summary_label.setText(ev.summary)

    def _on_recording_state(self, ev: msg.RecordingStateEvent) -> None:
        self.recording.on_recording_state(ev)
        self.connection.set_recording(ev.recording)
        self._rec_mono = time.monotonic()
        self.trackers.set_calibration_actions(take=bool(ev.session_dir),
                                              recording=ev.recording)

    # -- workflows (engine jobs) --------------------------------------------------------------
    def _take_dir(self) -> str | None:
        """The take being recorded, else the last one of this engine run."""
        st = self.recording.state
        return None if st is None or not st.session_dir else str(st.session_dir)

    def _wizard_shortcut(self) -> None:
        path = self.sessions.selected_path() if self.tabs.currentWidget() is self.sessions \
            else None
        self.open_wizard(path or self._take_dir() or self.sessions.selected_path())

    def open_wizard(self, session_dir: str | None) -> CalibrationWizard | None:
        """The calibration wizard for `session_dir` (non-modal)."""
        if not session_dir:
            self.show_message("no session to calibrate: record a take or select a session")
            return None
        if self.wizard is not None:
            self.wizard.close()
        method = str(self.settings.value("calibration/method", "vision") or "vision")
        w = CalibrationWizard(self.jobs, session_dir, method, self)
        w.method_page.group.buttonClicked.connect(
            lambda _b: self.settings.setValue("calibration/method", w.method_page.method))
        w.calibrated.connect(self._wizard_accepted)
        self.wizard = w
        w.show()
        return w

    def _wizard_accepted(self, outcome: dict) -> None:
        self.show_message(f"calibration v{outcome.get('version')} ({outcome.get('method')}) "
                          f"accepted: {outcome.get('status')}")
        if self.wizard is not None and self.wizard.session_dir == self._take_dir():
            self.trackers.show_calibration(outcome)
        if self.bridge.connected:
            self.sessions.refresh()

    def recalibrate_now(self) -> None:
        """During a take: count down while the subject holds an N-pose, then queue a pose
        calibration of the take from the moment of the click."""
        st = self.recording.state
        if not self.recording.recording or st is None or not st.session_dir:
            self.show_message("recalibrate now works during a take")
            return
        from_s = take_elapsed_s(st, self._rec_mono)
        if self.recalibrate.start(str(st.session_dir), from_s):
            self.show_message(f"recalibrating from {from_s:.1f} s: hold an N-pose still")

    def _recalibrate_countdown(self, left: int) -> None:
        self.trackers.show_busy(f"hold an N-pose still\u2026 {left}" if left
                                else "solving the pose calibration\u2026")

    def _recalibrated(self, outcome: dict) -> None:
        self.trackers.show_calibration(outcome)
        st = str(outcome.get("status"))
        self.trackers.show_notice(f"recalibrated: v{outcome.get('version')} (pose) {st}; "
                                  "each card shows its tracker", st)
        self.show_message(f"recalibrated: v{outcome.get('version')} {st}")

    def _recalibrate_failed(self, err: str) -> None:
        why = short_error(err, self._take_dir())
        self.trackers.show_notice(f"recalibration failed: {why}", "fail")
        self.show_message(f"recalibrate now: {why}")

    def check_drift(self) -> None:
        """The drift/slip monitor over the take (a check_calibration job); the verdict and
        suggestion per tracker show on the cards."""
        path = self._take_dir()
        if not path:
            self.show_message("no take to check")
            return
        self.trackers.show_busy("checking drift\u2026")

        def done(ev: msg.JobEvent) -> None:
            report = (ev.result or {}).get("report")
            st = str((ev.result or {}).get("status", "?"))
            if isinstance(report, dict):
                self.trackers.show_monitor(report)
            self.trackers.show_notice(f"drift monitor: {st}" + (
                "" if st == "ok" else "; the cards say which trackers and what to do"), st)
            self.show_message(f"drift monitor: {st}")

        def failed(err: str) -> None:
            why = short_error(err, path)
            self.trackers.show_notice(f"drift check failed: {why}", "fail")
            self.show_message(f"drift check: {why}")

        self.jobs.submit(msg.CheckCalibration(session=path), on_done=done, on_failed=failed)

    def process_sessions(self, paths: list, method: str, force: bool = False) -> None:
        """One process job per session, in order (the engine runs them one at a time)."""
        for path in paths:
            path = str(path)
            self.sessions.set_job_note(path, f"{method} queued")

            def change(ev: msg.JobEvent, p=path, m=method) -> None:
                if ev.state == "running":
                    frac = "" if ev.fraction is None else f" {ev.fraction * 100:.0f} %"
                    self.sessions.set_job_note(p, f"{m} \u25b6{frac}")

            def done(ev: msg.JobEvent, p=path, m=method) -> None:
                self.sessions.set_job_note(p, "")
                self.show_message(f"processed {Path(p).name} ({m})")
                if self.bridge.connected:
                    self.sessions.refresh()

            def failed(err: str, p=path, m=method) -> None:
                self.sessions.set_job_note(p, f"{m} \u2715 failed")
                self.show_message(f"process {Path(p).name}: {err}")

            self.jobs.submit(msg.Process(sessions=(path,), method=method, force=force),
                             on_done=done,
                             on_failed=failed, on_change=change)
        self.show_message(f"{len(paths)} process job{'s' if len(paths) != 1 else ''} queued "
                          f"({method})")

    def _info_for(self, path: str) -> dict | None:
        info = self.sessions.info
        return info if info is not None and info.get("path") == path else None

    def open_edit(self, path: str) -> SessionEditDialog:
        entry = self.sessions.entry(path) or {"path": path}
        d = SessionEditDialog(self.bridge, self.jobs, entry, self._info_for(path), self)
        d.message.connect(self.show_message)
        d.sessions_changed.connect(self.sessions.refresh)
        self.edit_dialog = d
        d.show()
        return d

    def open_export(self, path: str) -> ExportDialog:
        entry = self.sessions.entry(path) or {"path": path}
        d = ExportDialog(self.jobs, entry, self.settings, self)
        d.message.connect(self.show_message)
        self.export_dialog = d
        d.show()
        return d

    def open_playback(self, path: str) -> None:
        entry = self.sessions.entry(path) or {"path": path}
        info = self._info_for(path)
        self.playback.load(entry, info)
        self.tabs.setCurrentWidget(self.playback)
        if info is None:
            self.bridge.send(msg.SessionInfo(path=path),
                             lambda i: self.playback.set_info(i)
                             if self.playback.session == path else None,
                             lambda e: self.show_message(f"cannot read {path}: {e}"),
                             timeout=30.0)

    def _on_job(self, _ev: msg.JobEvent) -> None:
        active = self.jobs.active()
        running = [e for e in active if e.state == "running"]
        if not active:
            self.jobs_label.setText("")
            return
        text = f"jobs: {len(running)} running, {len(active) - len(running)} queued"
        if running and running[0].fraction is not None:
            text += f" ({running[0].kind} {running[0].fraction * 100:.0f} %)"
        self.jobs_label.setText(text)

    def _on_link_state(self, ev: msg.LinkStateEvent) -> None:
        self.connection.on_link_state(ev)
        self.recording.set_link_connected(ev.connected)
        if not ev.connected:
            self.trackers.set_commands_enabled(False, "no link")
        elif ev.protocol == "ascii":
            self.trackers.set_commands_enabled(
                False, "the RoSHI reference (ASCII) dongle takes no commands")
        elif ev.protocol != "binary":
            self.trackers.set_commands_enabled(False, "link protocol not detected yet")
        else:
            self.trackers.set_commands_enabled(True)

    def _on_error_event(self, ev: msg.ErrorEvent) -> None:
        self.recording.add_warning("error", ev.message)
        self.show_message(f"engine error: {ev.message}")
