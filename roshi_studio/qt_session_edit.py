"""Editing a recorded take: its markers (rename, move, delete), trimming it to a time range and
splitting it at its markers, as a dialog over one session.

Markers are edited at once with the engine's `edit_marker` command (append-only: a
`marker_edit` event in the session's events, nothing rewritten). Trimming and splitting are
engine jobs (`trim_session`, `split_session`) that write new sessions beside the take (the
take itself is never changed): trim → `<root>/<name>-trim` (or the name given), split →
`<root>/<name>_part01`, `_part02`, … Times are seconds from the take start.

Inputs: the session's `list_sessions` entry (path, started/stopped UTC ns) and its
`session_info` (markers `{t_utc_ns, label}`); both come from the engine.
"""

from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView, QDialog, QDialogButtonBox, QDoubleSpinBox, QFormLayout, QGroupBox,
    QHBoxLayout, QHeaderView, QLabel, QLineEdit, QPushButton, QTableWidget, QTableWidgetItem,
    QVBoxLayout, QWidget,
)

from roshi_engine.service import messages as msg
from roshi_studio.display import OKABE_ITO
from roshi_studio.qt_jobs import JobWatcher

MARKER_COLUMNS = ("time (s)", "label")


def _item(text: str, right: bool = False) -> QTableWidgetItem:
    it = QTableWidgetItem(text)
    it.setFlags(it.flags() & ~Qt.ItemFlag.ItemIsEditable)
    if right:
        it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
    return it


class SessionEditDialog(QDialog):
    """Markers, trim and split of one session (module docstring)."""

    sessions_changed = Signal()
    """New sessions were written (trim/split) or markers changed: refresh the browser."""
    message = Signal(str)

    def __init__(self, bridge, watcher: JobWatcher, entry: dict, info: dict | None = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("session_edit")
        self.bridge = bridge
        self.watcher = watcher
        self.entry = dict(entry)
        self.path = str(entry["path"])
        self.name = Path(self.path).name
        self.root = str(Path(self.path).parent)
        t0, t1 = entry.get("started_utc_ns"), entry.get("stopped_utc_ns")
        self.t0_ns = int(t0 or 0)
        self.duration_s = max(0.0, ((t1 or t0 or 0) - (t0 or 0)) / 1e9)
        self.markers: list[dict] = []
        self.shown = 0
        """How many times the marker table was filled (initially, and after each reload)."""
        self.setWindowTitle(f"Edit {self.name}")

        # -- markers --------------------------------------------------------------------------
        mbox = QGroupBox("Markers")
        self.marker_table = QTableWidget(0, len(MARKER_COLUMNS))
        self.marker_table.setObjectName("marker_table")
        self.marker_table.setHorizontalHeaderLabels(MARKER_COLUMNS)
        self.marker_table.verticalHeader().setVisible(False)
        self.marker_table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.marker_table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.marker_table.horizontalHeader().setSectionResizeMode(
            1, QHeaderView.ResizeMode.Stretch)
        self.marker_table.itemSelectionChanged.connect(self._marker_selected)
        self.label_edit = QLineEdit()
        self.label_edit.setObjectName("marker_label")
        self.time_edit = QDoubleSpinBox()
        self.time_edit.setObjectName("marker_time")
        self.time_edit.setDecimals(2)
        self.time_edit.setRange(0.0, max(self.duration_s, 0.01))
        self.time_edit.setSuffix(" s")
        self.rename_button = QPushButton("Rename")
        self.rename_button.clicked.connect(self.rename_marker)
        self.move_button = QPushButton("Move")
        self.move_button.clicked.connect(self.move_marker)
        self.delete_button = QPushButton("Delete")
        self.delete_button.clicked.connect(self.delete_marker)
        mform = QFormLayout()
        mform.addRow("Label", self.label_edit)
        mform.addRow("Time", self.time_edit)
        mbuttons = QHBoxLayout()
        for b in (self.rename_button, self.move_button, self.delete_button):
            mbuttons.addWidget(b)
        mbuttons.addStretch(1)
        ml = QVBoxLayout(mbox)
        ml.addWidget(self.marker_table, 1)
        ml.addLayout(mform)
        ml.addLayout(mbuttons)

        # -- trim -----------------------------------------------------------------------------
        tbox = QGroupBox("Trim into a new session")
        self.trim_from = QDoubleSpinBox()
        self.trim_from.setObjectName("trim_from")
        self.trim_to = QDoubleSpinBox()
        self.trim_to.setObjectName("trim_to")
        for sb in (self.trim_from, self.trim_to):
            sb.setDecimals(2)
            sb.setRange(0.0, max(self.duration_s, 0.01))
            sb.setSuffix(" s")
        self.trim_to.setValue(self.duration_s)
        self.trim_out = QLineEdit(f"{self.name}-trim")
        self.trim_out.setObjectName("trim_out")
        self.trim_button = QPushButton("Trim")
        self.trim_button.setObjectName("trim")
        self.trim_button.clicked.connect(self.trim)
        tform = QFormLayout(tbox)
        tform.addRow("From", self.trim_from)
        tform.addRow("To", self.trim_to)
        tform.addRow(f"New session in {self.root}/", self.trim_out)
        tform.addRow("", self.trim_button)

        # -- split ----------------------------------------------------------------------------
        sbox = QGroupBox("Split at the markers")
        self.split_label = QLabel()
        self.split_label.setWordWrap(True)
        self.split_button = QPushButton("Split")
        self.split_button.setObjectName("split")
        self.split_button.clicked.connect(self.split)
        sl = QVBoxLayout(sbox)
        sl.addWidget(self.split_label)
        sl.addWidget(self.split_button, 0, Qt.AlignmentFlag.AlignLeft)

        self.status = QLabel("")
        self.status.setObjectName("edit_status")
        self.status.setWordWrap(True)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close)
        buttons.rejected.connect(self.reject)
        right = QVBoxLayout()
        right.addWidget(tbox)
        right.addWidget(sbox)
        right.addStretch(1)
        body = QHBoxLayout()
        body.addWidget(mbox, 3)
        body.addLayout(right, 2)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel(f"<b>{self.name}</b> &nbsp; {self.duration_s:.1f} s &nbsp; "
                             f"<span style='color:#555'>{self.path}</span>"))
        lay.addLayout(body, 1)
        lay.addWidget(self.status)
        lay.addWidget(buttons)
        self.resize(900, 520)
        self.show_markers((info or {}).get("markers") or [])
        if info is None:
            self.reload()

    # -- markers ------------------------------------------------------------------------------
    def t_s(self, t_utc_ns: int) -> float:
        return (int(t_utc_ns) - self.t0_ns) / 1e9

    def show_markers(self, markers: list[dict]) -> None:
        self.shown += 1
        self.markers = sorted((dict(m) for m in markers), key=lambda m: int(m["t_utc_ns"]))
        self.marker_table.clearSelection()
        self.marker_table.setRowCount(len(self.markers))
        for r, mk in enumerate(self.markers):
            self.marker_table.setItem(r, 0, _item(f"{self.t_s(mk['t_utc_ns']):.2f}", True))
            self.marker_table.setItem(r, 1, _item(str(mk.get("label", ""))))
        n = len(self.markers)
        self.split_label.setText(f"{n} marker{'s' if n != 1 else ''}: up to {n + 1} new "
                                 f"sessions {self.name}_part01 … in {self.root}"
                                 if n else "no markers: add some (M while recording, or "
                                           "later with roshi marker) to split at them")
        self.split_button.setEnabled(n > 0)
        for b in (self.rename_button, self.move_button, self.delete_button):
            b.setEnabled(False)

    def reload(self) -> None:
        """Re-read the markers from the engine (`session_info`)."""
        self.bridge.send(msg.SessionInfo(path=self.path),
                         lambda info: self.show_markers(info.get("markers") or []),
                         lambda e: self._say(f"cannot read the session: {e}", error=True),
                         timeout=30.0)

    def selected_marker(self) -> dict | None:
        rows = self.marker_table.selectionModel().selectedRows()
        return self.markers[rows[0].row()] if rows else None

    def _marker_selected(self) -> None:
        mk = self.selected_marker()
        for b in (self.rename_button, self.move_button, self.delete_button):
            b.setEnabled(mk is not None)
        if mk is not None:
            self.label_edit.setText(str(mk.get("label", "")))
            self.time_edit.setValue(self.t_s(mk["t_utc_ns"]))

    def _edit(self, what: str, **kw) -> None:
        mk = self.selected_marker()
        if mk is None:
            self._say("select a marker first", error=True)
            return
        cmd = msg.EditMarker(session=self.path, target_t_utc_ns=int(mk["t_utc_ns"]), **kw)

        def done(_r: dict) -> None:
            self._say(f"marker {what}")
            self.reload()
            self.sessions_changed.emit()

        self.bridge.send(cmd, done, lambda e: self._say(f"could not edit the marker: {e}",
                                                        error=True))

    def rename_marker(self) -> None:
        self._edit("renamed", new_label=self.label_edit.text().strip())

    def move_marker(self) -> None:
        self._edit("moved", new_at=f"{self.time_edit.value():.3f}")

    def delete_marker(self) -> None:
        self._edit("deleted", delete=True)

    # -- trim / split ---------------------------------------------------------------------------
    def trim(self) -> None:
        a, b = self.trim_from.value(), self.trim_to.value()
        name = self.trim_out.text().strip()
        if b <= a:
            self._say("the end must come after the start", error=True)
            return
        if not name or "/" in name:
            self._say("give a folder name for the new session", error=True)
            return
        cmd = msg.TrimSession(session=self.path, out=str(Path(self.root) / name),
                              from_t=f"{a:.3f}", to_t=f"{b:.3f}")
        self._say(f"trimming {a:.2f}–{b:.2f} s into {name}\u2026")
        self.watcher.submit(cmd, on_done=lambda ev: self._job_done(
            f"new session {(ev.result or {}).get('path')}"),
            on_failed=lambda e: self._say(f"trim failed: {e}", error=True))

    def split(self) -> None:
        cmd = msg.SplitSession(session=self.path, out_root=self.root)
        self._say("splitting at the markers\u2026")
        self.watcher.submit(cmd, on_done=lambda ev: self._job_done(
            f"{len((ev.result or {}).get('paths') or [])} new sessions"),
            on_failed=lambda e: self._say(f"split failed: {e}", error=True))

    def _job_done(self, text: str) -> None:
        self._say(text)
        self.sessions_changed.emit()

    def _say(self, text: str, error: bool = False) -> None:
        self.status.setText(("\u2715 " if error else "") + text)
        self.status.setStyleSheet(f"background: {OKABE_ITO['vermillion']}; color: #000000; "
                                  "padding: 3px;" if error else "")
        self.message.emit(text)
