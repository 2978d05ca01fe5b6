"""The export dialog: write a session's processed body motion in a format (an engine `export`
job), or retarget it to a robot (a `retarget` job) and show the robot-readiness report.

Formats are the engine's table (`roshi_engine.export.FORMATS`: npz, amass, bvh, csv, mcap,
robot-episode); the default output is `<session>/exports/<method or pose>.<ext>` as the CLI's.
Retargeting writes `<session>/retarget/<robot>.csv` by default (plus motion.npz and the readiness
report beside it); the job's result carries the report (`report`: pass/fail overall and per
marker segment, with the failures in words), shown in the dialog.

Choices persist in QSettings (format, fps, robot).
"""

from __future__ import annotations

import json
from pathlib import Path

from PySide6.QtCore import QSettings, Qt, Signal
from PySide6.QtWidgets import (
    QComboBox, QDialog, QDialogButtonBox, QDoubleSpinBox, QFileDialog, QFormLayout, QGroupBox,
    QHBoxLayout, QHeaderView, QLabel, QLineEdit, QPlainTextEdit, QPushButton, QTableWidget,
    QTableWidgetItem, QVBoxLayout, QWidget,
)

from roshi_engine.export import FORMATS
from roshi_engine.service import messages as msg
from roshi_studio.display import OKABE_ITO
from roshi_studio.qt_jobs import JobWatcher

ROBOTS = ("unitree_g1",)
"""Robots offered for retargeting (the engine's robot table)."""
LATEST = "latest result"
"""The method choice that lets the engine take the most recent pose result."""


def default_export_path(session: str, fmt: str, method: str | None) -> str:
    """`<session>/exports/<method or 'pose'>.<ext>` (the CLI's default)."""
    return str(Path(session) / "exports" / f"{method or 'pose'}.{FORMATS[fmt].ext}")


def default_retarget_path(session: str, robot: str) -> str:
    return str(Path(session) / "retarget" / f"{robot}.csv")


class ReadinessView(QWidget):
    """A robot-readiness report: the verdict, one row per segment, and the JSON."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.verdict = QLabel("no report yet")
        self.verdict.setObjectName("readiness_verdict")
        self.verdict.setWordWrap(True)
        self.table = QTableWidget(0, 3)
        self.table.setObjectName("readiness_segments")
        self.table.setHorizontalHeaderLabels(("segment", "verdict", "failures"))
        self.table.verticalHeader().setVisible(False)
        self.table.horizontalHeader().setSectionResizeMode(2, QHeaderView.ResizeMode.Stretch)
        self.json = QPlainTextEdit()
        self.json.setObjectName("readiness_json")
        self.json.setReadOnly(True)
        self.json.setMaximumHeight(120)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.verdict)
        lay.addWidget(self.table, 1)
        lay.addWidget(self.json)
        self.report: dict | None = None

    def show_report(self, report: dict) -> None:
        self.report = report
        ok = bool(report.get("pass"))
        segs = list(report.get("segments") or [])
        n_ok = sum(1 for s in segs if s.get("pass"))
        colour = OKABE_ITO["bluish_green"] if ok else OKABE_ITO["vermillion"]
        fails = "; ".join(report.get("failures") or [])
        word = "\u2713 PASS" if ok else "\u2715 FAIL"
        self.verdict.setText(f"{word}: {report.get('robot')}, "
                             f"{n_ok}/{len(segs)} segments pass, {report.get('num_frames')} "
                             f"frames" + (f" \u2014 {fails}" if fails else ""))
        self.verdict.setStyleSheet(f"background: {colour}; color: #000000; padding: 4px; "
                                   "font-weight: bold;")
        self.table.setRowCount(len(segs))
        for r, s in enumerate(segs):
            cells = (f"{s.get('start_s', 0):.1f}\u2013{s.get('end_s', 0):.1f} s "
                     f"{s.get('label', '')}",
                     "\u2713 pass" if s.get("pass") else "\u2715 fail",
                     "; ".join(s.get("failures") or []) or "\u2013")
            for c, text in enumerate(cells):
                it = QTableWidgetItem(text)
                it.setFlags(it.flags() & ~Qt.ItemFlag.ItemIsEditable)
                self.table.setItem(r, c, it)
        self.json.setPlainText(json.dumps(report, indent=2, default=str))


class ExportDialog(QDialog):
    """Export / retarget one session (module docstring)."""

    exported = Signal(str)
    """The path an export job wrote."""
    message = Signal(str)

    def __init__(self, watcher: JobWatcher, entry: dict, settings: QSettings | None = None,
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("export_dialog")
        self.watcher = watcher
        self.settings = settings
        self.path = str(entry["path"])
        self.setWindowTitle(f"Export {Path(self.path).name}")
        self.last_result: dict | None = None
        methods = list(entry.get("pose_methods") or [])

        # -- export ---------------------------------------------------------------------------
        ebox = QGroupBox("Export")
        self.format = QComboBox()
        self.format.setObjectName("export_format")
        for name, row in FORMATS.items():
            self.format.addItem(name)
            self.format.setItemData(self.format.count() - 1, row.description,
                                    Qt.ItemDataRole.ToolTipRole)
        self.method = QComboBox()
        self.method.setObjectName("export_method")
        self.method.addItems([LATEST, *methods])
        self.fps = QDoubleSpinBox()
        self.fps.setObjectName("export_fps")
        self.fps.setRange(1.0, 240.0)
        self.fps.setDecimals(1)
        self.fps.setSuffix(" fps")
        self.out = QLineEdit()
        self.out.setObjectName("export_out")
        self._out_edited = False
        self.out.textEdited.connect(lambda _t: setattr(self, "_out_edited", True))
        browse = QPushButton("\u2026")
        browse.setToolTip("choose the output file")
        browse.clicked.connect(self._browse)
        out_row = QHBoxLayout()
        out_row.addWidget(self.out, 1)
        out_row.addWidget(browse)
        self.export_button = QPushButton("Export")
        self.export_button.setObjectName("export")
        self.export_button.clicked.connect(self.export)
        form = QFormLayout(ebox)
        form.addRow("Format", self.format)
        form.addRow("Motion", self.method)
        form.addRow("Frame rate", self.fps)
        form.addRow("Write to", out_row)
        form.addRow("", self.export_button)
        if not methods:
            note = QLabel("This session has no processed motion yet: process it first "
                          "(Sessions → Process).")
            note.setWordWrap(True)
            note.setStyleSheet(f"background: {OKABE_ITO['orange']}; color: #000000; "
                               "padding: 3px;")
            form.addRow(note)

        # -- retarget -------------------------------------------------------------------------
        rbox = QGroupBox("Retarget to a robot")
        self.robot = QComboBox()
        self.robot.setObjectName("retarget_robot")
        self.robot.addItems(list(ROBOTS))
        self.robot_out = QLineEdit(default_retarget_path(self.path, ROBOTS[0]))
        self.robot_out.setObjectName("retarget_out")
        self.robot_model = QLineEdit()
        self.robot_model.setPlaceholderText("empty: $MENAGERIE_ROOT or the menagerie package")
        self.retarget_button = QPushButton("Retarget")
        self.retarget_button.setObjectName("retarget")
        self.retarget_button.clicked.connect(self.retarget)
        self.readiness = ReadinessView()
        rform = QFormLayout()
        rform.addRow("Robot", self.robot)
        rform.addRow("Model", self.robot_model)
        rform.addRow("Write CSV to", self.robot_out)
        rform.addRow("", self.retarget_button)
        rl = QVBoxLayout(rbox)
        rl.addLayout(rform)
        rl.addWidget(self.readiness, 1)

        self.status = QLabel("")
        self.status.setObjectName("export_status")
        self.status.setWordWrap(True)
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Close)
        buttons.rejected.connect(self.reject)
        body = QHBoxLayout()
        left = QVBoxLayout()
        left.addWidget(ebox)
        left.addStretch(1)
        body.addLayout(left, 1)
        body.addWidget(rbox, 1)
        lay = QVBoxLayout(self)
        lay.addLayout(body, 1)
        lay.addWidget(self.status)
        lay.addWidget(buttons)
        self.resize(980, 560)

        s = settings
        fmt = str(s.value("export/format", "npz")) if s is not None else "npz"
        self.format.setCurrentText(fmt if fmt in FORMATS else "npz")
        try:
            self.fps.setValue(float(s.value("export/fps", 30.0)) if s is not None else 30.0)
        except (TypeError, ValueError):
            self.fps.setValue(30.0)
        self.format.currentTextChanged.connect(self._default_out)
        self.method.currentTextChanged.connect(self._default_out)
        self._default_out()

    # -- helpers ------------------------------------------------------------------------------
    @property
    def chosen_method(self) -> str | None:
        m = self.method.currentText()
        return None if m == LATEST else m

    def _default_out(self, *_a) -> None:
        if not self._out_edited:
            self.out.setText(default_export_path(self.path, self.format.currentText(),
                                                 self.chosen_method))

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Export to", self.out.text())
        if path:
            self.out.setText(path)
            self._out_edited = True

    def _save_settings(self) -> None:
        if self.settings is not None:
            self.settings.setValue("export/format", self.format.currentText())
            self.settings.setValue("export/fps", self.fps.value())

    def _say(self, text: str, error: bool = False) -> None:
        self.status.setText(("\u2715 " if error else "") + text)
        self.status.setStyleSheet(f"background: {OKABE_ITO['vermillion']}; color: #000000; "
                                  "padding: 3px;" if error else "")
        self.message.emit(text)

    # -- jobs ---------------------------------------------------------------------------------
    def export(self) -> None:
        out = self.out.text().strip()
        if not out:
            self._say("give the output path", error=True)
            return
        self._save_settings()
        cmd = msg.Export(session=self.path, format=self.format.currentText(), out=out,
                         fps=float(self.fps.value()), method=self.chosen_method)
        self.export_button.setEnabled(False)
        self._say(f"exporting as {cmd.format} to {out}\u2026")

        def done(ev: msg.JobEvent) -> None:
            self.export_button.setEnabled(True)
            self.last_result = ev.result or {}
            path = str(self.last_result.get("path", out))
            self._say(f"\u2713 exported: {path}")
            if isinstance(self.last_result.get("report"), dict):
                self.readiness.show_report(self.last_result["report"])
            self.exported.emit(path)

        def failed(err: str) -> None:
            self.export_button.setEnabled(True)
            self._say(f"export failed: {err}", error=True)

        self.watcher.submit(cmd, on_done=done, on_failed=failed)

    def retarget(self) -> None:
        out = self.robot_out.text().strip()
        if not out:
            self._say("give the CSV path", error=True)
            return
        cmd = msg.Retarget(session=self.path, out=out, robot=self.robot.currentText(),
                           robot_model=self.robot_model.text().strip() or None,
                           fps=float(self.fps.value()))
        self.retarget_button.setEnabled(False)
        self._say(f"retargeting to {cmd.robot}\u2026")

        def done(ev: msg.JobEvent) -> None:
            self.retarget_button.setEnabled(True)
            res = ev.result or {}
            self.last_result = res
            report = res.get("report")
            if isinstance(report, dict) and report:
                self.readiness.show_report(report)
                self._say(f"\u2713 retargeted: {out}")
            else:
                self._say(f"\u2713 retargeted: {out} (no readiness report in the result)")

        def failed(err: str) -> None:
            self.retarget_button.setEnabled(True)
            self._say(f"retarget failed: {err}", error=True)

        self.watcher.submit(cmd, on_done=done, on_failed=failed)
