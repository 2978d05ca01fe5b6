"""The session browser: the sessions under the sessions root (the engine's `list_sessions`),
and the details of the selected one (the engine's `session_info`, the same as `roshi info`).

Columns: session, created, duration, trackers, subject, calibration (the newest version and
its status), processed (the pose methods with a saved result, `pose/<method>/pose.npz`, and the
state of a process job working on the session), state (closed / recording / crashed …, and
"recovered" when a crashed take was repaired on reading).

Several rows can be selected (a day's takes): "Process" queues one engine `process` job per
selected session with the chosen method. The other actions work on the current row: the
calibration wizard, the edit dialog (trim, split, markers), the export dialog and playback;
the browser only asks for them (signals), the main window opens them.
"""

from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView, QCheckBox, QComboBox, QHBoxLayout, QHeaderView, QLabel, QLineEdit, QPushButton,
    QSplitter, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget,
)

from roshi_engine.pose.methods import METHOD_NAMES
from roshi_engine.service.messages import ListSessions, SessionInfo
from roshi_studio.display import fmt_duration, fmt_opt

SESSION_COLUMNS = ("session", "created (UTC)", "duration", "trackers", "subject",
                   "calibration", "processed", "state")
"""Columns of the session list."""
TRACKER_COLUMNS = ("segment", "id", "samples", "duration", "rate Hz", "loss %", "gaps",
                   "battery %")
"""Columns of the selected session's tracker table."""


def session_state_text(entry: dict) -> str:
    """The state column: manifest state, "recording now" for the take in progress, "in use" for
    one another recorder holds, or the reason it could not be read."""
    if entry.get("error"):
        return "unreadable: " + str(entry["error"])
    if entry.get("recording"):
        return "\u25cf recording now"
    state = str(entry.get("state") or "?")
    if state == "recording" and not entry.get("live"):
        return "recording (interrupted: recovered when opened)"
    return state


def calibration_text(entry: dict) -> str:
    """The calibration column: "v2 vision ✓ pass" for the newest version, "–" if none."""
    cals = entry.get("calibrations") or []
    if not cals:
        return "\u2013"
    c = cals[-1]
    st = str(c.get("status") or "?")
    sym = {"pass": "\u2713", "warn": "!", "fail": "\u2715"}.get(st, "?")
    more = f" (+{len(cals) - 1})" if len(cals) > 1 else ""
    return f"v{c.get('version')} {c.get('method')} {sym} {st}{more}"


def processed_text(entry: dict, job_note: str = "") -> str:
    """The processed column: the methods done ("imu-naive, roshi"), and a job's state."""
    done = ", ".join(entry.get("pose_methods") or []) or "\u2013"
    return f"{done}  [{job_note}]" if job_note else done


def _item(text: str, sort_key=None, align_right: bool = False) -> QTableWidgetItem:
    it = QTableWidgetItem(text)
    it.setFlags(it.flags() & ~Qt.ItemFlag.ItemIsEditable)
    if sort_key is not None:
        it.setData(Qt.ItemDataRole.UserRole, sort_key)
    if align_right:
        it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
    return it


class SessionBrowser(QWidget):
    """Lists sessions under a root folder and shows one session's details."""

    message = Signal(str)
    """A one-line message for the status bar."""
    root_changed = Signal(str)
    listed = Signal(list)
    """The sessions listed (entries of `list_sessions`), after each refresh."""
    info_shown = Signal(dict)
    """The `session_info` of the selected session, once shown."""
    process_requested = Signal(list, str, bool)
    """(session paths, method, force): queue process jobs."""
    calibrate_requested = Signal(str)
    edit_requested = Signal(str)
    export_requested = Signal(str)
    play_requested = Signal(str)

    def __init__(self, bridge, root: str = "", parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.bridge = bridge
        self.entries: list[dict] = []
        self.info: dict | None = None
        self.job_notes: dict[str, str] = {}
        """session path → a job's state shown in the processed column ("imu-naive ▶ 40 %")."""
        self.root = QLineEdit(root)
        self.root.setPlaceholderText("folder holding session folders")
        self.root.returnPressed.connect(self.refresh)
        self.root.editingFinished.connect(lambda: self.root_changed.emit(self.root.text()))
        self.refresh_button = QPushButton("Refresh (F5)")
        self.refresh_button.clicked.connect(self.refresh)
        top = QHBoxLayout()
        top.addWidget(QLabel("Sessions in"))
        top.addWidget(self.root, 1)
        top.addWidget(self.refresh_button)

        self.table = QTableWidget(0, len(SESSION_COLUMNS))
        self.table.setObjectName("sessions_table")
        self.table.setHorizontalHeaderLabels(SESSION_COLUMNS)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.ExtendedSelection)
        self.table.verticalHeader().setVisible(False)
        hh = self.table.horizontalHeader()
        hh.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        hh.setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
        self.table.itemSelectionChanged.connect(self._selected)
        self.table.doubleClicked.connect(lambda _i: self._request(self.play_requested))

        self.method = QComboBox()
        self.method.setObjectName("process_method")
        self.method.addItems(list(METHOD_NAMES))
        self.method.setToolTip("pose method: imu-naive (fastest) … roshi (the full method)")
        self.force = QCheckBox("again")
        self.force.setObjectName("process_force")
        self.force.setToolTip("process even when the session is up to date (same inputs, same "
                              "parameters); otherwise such takes are skipped")
        self.process_button = QPushButton("Process selected")
        self.process_button.setObjectName("process_selected")
        self.process_button.setToolTip("queue one process job per selected session (select "
                                       "several rows with Ctrl/Shift)  [Ctrl+P]")
        self.process_button.clicked.connect(self.request_process)
        self.calibrate_button = QPushButton("Calibrate\u2026")
        self.calibrate_button.clicked.connect(lambda: self._request(self.calibrate_requested))
        self.edit_button = QPushButton("Trim / split / markers\u2026")
        self.edit_button.clicked.connect(lambda: self._request(self.edit_requested))
        self.export_button = QPushButton("Export\u2026")
        self.export_button.setToolTip("export or retarget the processed motion  [Ctrl+E]")
        self.export_button.clicked.connect(lambda: self._request(self.export_requested))
        self.play_button = QPushButton("Play")
        self.play_button.setToolTip("open the session in the playback tab (double-click)")
        self.play_button.clicked.connect(lambda: self._request(self.play_requested))
        actions = QHBoxLayout()
        actions.addWidget(QLabel("Method"))
        actions.addWidget(self.method)
        actions.addWidget(self.force)
        actions.addWidget(self.process_button)
        actions.addSpacing(12)
        for b in (self.calibrate_button, self.edit_button, self.export_button,
                  self.play_button):
            actions.addWidget(b)
        actions.addStretch(1)
        self._update_actions()

        self.details = QLabel("select a session to see its trackers")
        self.details.setWordWrap(True)
        self.details.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.trackers = QTableWidget(0, len(TRACKER_COLUMNS))
        self.trackers.setObjectName("session_trackers")
        self.trackers.setHorizontalHeaderLabels(TRACKER_COLUMNS)
        self.trackers.verticalHeader().setVisible(False)
        th = self.trackers.horizontalHeader()
        th.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        th.setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
        row_h = self.fontMetrics().height() + 6
        for t in (self.table, self.trackers):
            t.verticalHeader().setDefaultSectionSize(row_h)
            t.setAlternatingRowColors(True)
        lower = QWidget()
        ll = QVBoxLayout(lower)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.details)
        ll.addWidget(self.trackers, 1)

        split = QSplitter(Qt.Orientation.Vertical)
        split.addWidget(self.table)
        split.addWidget(lower)
        split.setStretchFactor(0, 1)
        split.setStretchFactor(1, 1)
        split.setChildrenCollapsible(False)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 6, 6, 6)
        lay.addLayout(top)
        lay.addLayout(actions)
        lay.addWidget(split, 1)

    def set_root(self, root: str) -> None:
        if root != self.root.text():
            self.root.setText(root)

    # -- list ---------------------------------------------------------------------------------
    def refresh(self) -> None:
        """Ask the engine for the sessions under the root."""
        root = self.root.text().strip()
        if not root:
            self.message.emit("choose a sessions folder")
            return
        self.root_changed.emit(root)
        self.refresh_button.setEnabled(False)

        def done(result: dict) -> None:
            self.refresh_button.setEnabled(True)
            self.show_sessions(list(result.get("sessions", [])))

        def failed(err: str) -> None:
            self.refresh_button.setEnabled(True)
            self.message.emit(f"could not list sessions: {err}")

        self.bridge.send(ListSessions(root=root), done, failed)

    def show_sessions(self, entries: list[dict]) -> None:
        """Fill the table (entries as `list_sessions` returns them, newest first)."""
        selected = self.selected_path()
        self.entries = entries
        self.table.setSortingEnabled(False)
        self.table.setRowCount(len(entries))
        for r, e in enumerate(entries):
            name = str(e.get("path", "")).rstrip("/").rsplit("/", 1)[-1]
            created = str(e.get("created_utc") or "\u2013").replace("T", " ").rstrip("Z")
            dur = e.get("duration_s")
            subj = e.get("subject") or {}
            who = " ".join(x for x in (subj.get("name") or "", subj.get("id") or "") if x) \
                if isinstance(subj, dict) else str(subj)
            cells = (_item(name), _item(created),
                     _item("in progress" if dur is None and e.get("recording")
                           else fmt_duration(dur), align_right=True),
                     _item(fmt_opt(e.get("n_trackers"), "d"), align_right=True),
                     _item(who or "\u2013"), _item(calibration_text(e)),
                     _item(processed_text(e, self.job_notes.get(str(e.get("path")), ""))),
                     _item(session_state_text(e)))
            cells[0].setToolTip(str(e.get("path", "")))
            cells[0].setData(Qt.ItemDataRole.UserRole, e.get("path"))
            for c, it in enumerate(cells):
                self.table.setItem(r, c, it)
        if selected:
            self.select_path(selected)
        self.message.emit(f"{len(entries)} session{'s' if len(entries) != 1 else ''} in "
                          f"{self.root.text()}")
        self.listed.emit(entries)

    def selected_path(self) -> str | None:
        """The current row's session (the one whose details are shown)."""
        paths = self.selected_paths()
        if not paths:
            return None
        cur = self.table.currentRow()
        it = self.table.item(cur, 0) if cur >= 0 else None
        p = None if it is None else it.data(Qt.ItemDataRole.UserRole)
        return p if p in paths else paths[0]

    def selected_paths(self) -> list[str]:
        """Every selected session, in table order."""
        model = self.table.selectionModel()
        rows = sorted(i.row() for i in model.selectedRows()) if model else []
        out = []
        for r in rows:
            it = self.table.item(r, 0)
            if it is not None and it.data(Qt.ItemDataRole.UserRole):
                out.append(str(it.data(Qt.ItemDataRole.UserRole)))
        return out

    def entry(self, path: str) -> dict:
        """The `list_sessions` entry of `path` ({} if not listed)."""
        return next((e for e in self.entries if e.get("path") == path), {})

    def _request(self, signal) -> None:
        path = self.selected_path()
        if not path:
            self.message.emit("select a session first")
            return
        signal.emit(path)

    def request_process(self) -> None:
        """Ask for process jobs for every selected session with the chosen method."""
        paths = [p for p in self.selected_paths() if not self.entry(p).get("recording")]
        if not paths:
            self.message.emit("select the sessions to process (not the take being recorded)")
            return
        self.process_requested.emit(paths, self.method.currentText(), self.force.isChecked())

    def set_job_note(self, path: str, note: str) -> None:
        """Show a job's state for `path` in the processed column ("" clears it)."""
        if note:
            self.job_notes[path] = note
        else:
            self.job_notes.pop(path, None)
        for r in range(self.table.rowCount()):
            it = self.table.item(r, 0)
            if it is not None and it.data(Qt.ItemDataRole.UserRole) == path:
                self.table.item(r, 6).setText(processed_text(self.entry(path), note))

    def _update_actions(self) -> None:
        n = len(self.selected_paths())
        self.process_button.setEnabled(n > 0)
        self.process_button.setText(f"Process {n} selected" if n > 1 else "Process selected")
        for b in (self.calibrate_button, self.edit_button, self.export_button,
                  self.play_button):
            b.setEnabled(n > 0)

    def select_path(self, path: str) -> bool:
        """Select the row of `path` (shows its details); False if not listed."""
        for r in range(self.table.rowCount()):
            it = self.table.item(r, 0)
            if it is not None and it.data(Qt.ItemDataRole.UserRole) == path:
                self.table.selectRow(r)
                return True
        return False

    # -- details ------------------------------------------------------------------------------
    def _selected(self) -> None:
        self._update_actions()
        path = self.selected_path()
        if not path or (self.info is not None and self.info.get("path") == path
                        and len(self.selected_paths()) > 1):
            return
        entry = next((e for e in self.entries if e.get("path") == path), {})
        if entry.get("recording"):
            self.details.setText(f"{path}\nrecording now: details once the take is stopped")
            self.trackers.setRowCount(0)
            return
        self.details.setText(f"{path}\nreading\u2026")

        def done(info: dict) -> None:
            if self.selected_path() == path:
                self.show_info(info)

        def failed(err: str) -> None:
            if self.selected_path() == path:
                self.details.setText(f"{path}\ncannot read: {err}")
                self.trackers.setRowCount(0)

        self.bridge.send(SessionInfo(path=path), done, failed, timeout=30.0)

    def show_info(self, info: dict) -> None:
        """Show one `session_info` result."""
        self.info = info
        sub = info.get("subject") or {}
        who = " ".join(x for x in (sub.get("name") or "", f"({sub['id']})" if sub.get("id")
                                   else "") if x) or "\u2013"
        if sub.get("height_m"):
            who += f", {sub['height_m']:.2f} m"
        state = str(info.get("state", "?"))
        if info.get("recovered"):
            state += " (recovered after a crash)"
        events = ", ".join(f"{k} {v}" for k, v in (info.get("events") or {}).items()) or "\u2013"
        markers = info.get("markers") or []
        self.details.setText(
            f"<b>{info.get('id', '')}</b> &nbsp; {info.get('path', '')}<br>"
            f"state: {state} &nbsp;·&nbsp; subject: {who} &nbsp;·&nbsp; protocol: "
            f"{info.get('protocol', '?')} &nbsp;·&nbsp; duration: "
            f"{float(info.get('duration_s') or 0.0):.1f} s &nbsp;·&nbsp; markers: {len(markers)}"
            f"<br>events: {events}")
        rows = list((info.get("trackers") or {}).items())
        self.trackers.setRowCount(len(rows))
        for r, (seg, t) in enumerate(rows):
            cells = (seg, str(t.get("tracker_id", "")), f"{t.get('samples', 0):,}",
                     f"{float(t.get('duration_s') or 0.0):.2f} s",
                     f"{float(t.get('rate_hz') or 0.0):.1f}", fmt_opt(t.get("loss_pct"), ".2f"),
                     str(len(t.get("gaps") or [])), fmt_opt(t.get("battery_pct_last"), ".0f"))
            for c, text in enumerate(cells):
                self.trackers.setItem(r, c, _item(text, align_right=c > 0))
        self.info_shown.emit(info)
