"""The calibration wizard and the one-click "Recalibrate now".

`CalibrationWizard` (QWizard) walks the operator through one calibration of a session:

1. method: vision (tags filmed by the RoSHI phone app or any video camera, imported into the
   session), pose (an N-pose held still) or motion (N-pose, then each joint moved), or automatic;
   optionally the time from which the new version applies;
2. guidance: what to do, step by step, for that method;
3. solve: a `calibrate` job in the engine (progress shown), then per-tag counters and the
   per-tracker quality table with the reasons, from the job's result
   (`CalibrationOutcome.to_dict()`: the engine has no live detection feed, so the counters are
   the frames the solve used — tag seen with a body estimate / with an IMU sample — and turn
   green when they reach the quality thresholds);
4. accept: the engine stored the result as a new calibration version (versions are append-only:
   a later one supersedes it); Finish ("Accept") closes the wizard and reports it.

`RecalibrateNow` is the mid-take shortcut: it counts down `HOLD_S` seconds while the subject
holds an N-pose, then queues a `calibrate` job with method "pose" on the take being recorded,
from the moment the button was pressed (the engine reads a session while it records).

The studio computes nothing here: everything is a job in the engine, through the bridge.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from PySide6.QtCore import QObject, Qt, QTimer, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (
    QButtonGroup, QFormLayout, QGridLayout, QHBoxLayout, QHeaderView, QLabel, QLineEdit,
    QProgressBar, QPushButton, QRadioButton, QTableWidget, QTableWidgetItem, QVBoxLayout,
    QWidget, QWizard, QWizardPage,
)

from roshi_engine.service import messages as msg
from roshi_studio.display import GREY, OKABE_ITO
from roshi_studio.qt_jobs import JobWatcher

HOLD_S = 3
"""Seconds the subject holds the N-pose after "Recalibrate now" before the job is queued (the
pose method needs a still window of about 2 s)."""

STATUS_STYLES: dict[str, tuple[str, str]] = {
    "pass": ("\u2713", OKABE_ITO["bluish_green"]),
    "warn": ("!", OKABE_ITO["orange"]),
    "fail": ("\u2715", OKABE_ITO["vermillion"]),
    "ok": ("\u2713", OKABE_ITO["bluish_green"]),
    "watch": ("!", OKABE_ITO["orange"]),
    "recalibrate": ("\u27f3", OKABE_ITO["vermillion"]),
}
"""Calibration / monitor status → (symbol, colour); the word is always shown too."""


@dataclass(frozen=True)
class CalibrationMethod:
    """One choice on the method page."""

    name: str
    """The `calibrate` job's method ("auto", "vision", "pose", "motion")."""
    title: str
    """Radio button text."""
    summary: str
    """One sentence under it."""
    steps: tuple[str, ...]
    """Guidance, one step per item (rich text allowed)."""


CALIBRATION_METHODS: tuple[CalibrationMethod, ...] = (
    CalibrationMethod(
        "vision", "Vision: tags filmed with the RoSHI app or a video file",
        "Most accurate. Needs a calibration recording imported into the session.",
        ("Print the tag sheet (<code>roshi tags --out sheet.pdf</code>) and fix tag <i>k</i> "
         "on tracker <i>k</i>+1 so that it faces outwards.",
         "Film the subject with the RoSHI phone app (or any camera): 2–3 m away, turning "
         "round slowly once, every limb visible for a few seconds.",
         "Import the recording into this session: <code>roshi import roshi RECORDING "
         "--session SESSION</code> (tag detections and body estimates). The studio does not "
         "import videos itself yet.",
         "Solve: each tag's frames are matched to its tracker's IMU samples. A tag needs at "
         "least 10 frames with a body estimate and 60 with an IMU sample.")),
    CalibrationMethod(
        "pose", "Pose: an N-pose held still",
        "No camera needed. Mountings from a known pose; heading is a shared gauge.",
        ("Stand upright in an N-pose: arms hanging by the sides, palms in, feet hip-width "
         "apart, looking straight ahead.",
         "Hold it still for at least 2 s (every tracker turning slower than the stillness "
         "limit), at the start of the take or at the time given on the first page.",
         "Solve: the earliest still window at/after that time is taken as the N-pose.")),
    CalibrationMethod(
        "motion", "Motion: N-pose, then each joint moved",
        "No camera needed. Refines the pose method with hinge axes (needs gyro samples).",
        ("Hold an N-pose still for 2 s, as for the pose method.",
         "Then move each joint through its range: bend elbows and knees, swing the arms "
         "forwards and sideways, lift each knee.",
         "Solve: the pose result is refined with the hinge axes seen over the whole take.")),
    CalibrationMethod(
        "auto", "Automatic",
        "Vision when the session holds an imported calibration recording; otherwise the "
        "engine says which method the data allows.",
        ("Nothing to do here: the engine picks the method from the session's data.",)),
)
"""The methods offered, in order."""


def status_text(status: str) -> str:
    """"pass" → "✓ pass" (symbol and word, never colour alone)."""
    return f"{STATUS_STYLES.get(status, ('?', GREY))[0]} {status}"


def status_colour(status: str) -> str:
    return STATUS_STYLES.get(status, ("?", GREY))[1]


def _deg(x: float | None) -> str:
    return "\u2013" if x is None else f"{x:.1f}\u00b0"


def _item(text: str, *, right: bool = False, colour: str | None = None) -> QTableWidgetItem:
    it = QTableWidgetItem(text)
    it.setFlags(it.flags() & ~Qt.ItemFlag.ItemIsEditable)
    if right:
        it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
    if colour is not None:
        c = QColor(colour)
        c.setAlpha(140)
        it.setBackground(c)
    return it


QUALITY_COLUMNS = ("id", "segment", "status", "frames", "spread", "heading", "reason")
"""Columns of the per-tracker quality table."""


class QualityTable(QTableWidget):
    """Per-tracker calibration quality from a `calibrate` job's `outcome`."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(0, len(QUALITY_COLUMNS), parent)
        self.setObjectName("quality_table")
        self.setHorizontalHeaderLabels(QUALITY_COLUMNS)
        self.verticalHeader().setVisible(False)
        self.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 6)
        hh = self.horizontalHeader()
        hh.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        hh.setSectionResizeMode(6, QHeaderView.ResizeMode.Stretch)
        self.setWordWrap(True)

    def show_outcome(self, outcome: dict) -> None:
        trackers = list(outcome.get("trackers") or [])
        self.setRowCount(len(trackers))
        for r, t in enumerate(trackers):
            st = str(t.get("status", "?"))
            reasons = list(t.get("reasons") or [])
            cells = (_item(str(t.get("tracker_id", "")), right=True),
                     _item(str(t.get("segment", "")).replace("_", " ")),
                     _item(status_text(st), colour=status_colour(st)),
                     _item(str(t.get("num_samples", 0)), right=True),
                     _item(_deg(t.get("dispersion_deg")), right=True),
                     _item(_deg(t.get("heading_deg")), right=True),
                     _item("; ".join(reasons) or "ok"))
            cells[6].setToolTip("\n".join(reasons) or "passes every check")
            for c, it in enumerate(cells):
                self.setItem(r, c, it)

    def status_of(self, segment: str) -> str | None:
        for r in range(self.rowCount()):
            if self.item(r, 1).text() == segment.replace("_", " "):
                return self.item(r, 2).text().split(" ", 1)[-1]
        return None


class TagCounters(QWidget):
    """One tile per tag/tracker: the frames the solve used, green once there are enough."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("tag_counters")
        self.tiles: dict[int, QLabel] = {}
        self.states: dict[int, str] = {}
        """tracker id → "enough" | "few" | "none" | "unknown"."""
        self._grid = QGridLayout(self)
        self._grid.setContentsMargins(0, 0, 0, 0)
        self._grid.setSpacing(4)
        self.reset()

    def reset(self, n: int = 9) -> None:
        for t in self.tiles.values():
            t.deleteLater()
        self.tiles.clear()
        self.states.clear()
        for i in range(n):
            self._tile(i + 1, f"tag {i} \u2192 tracker {i + 1}\n\u2013", "unknown")

    def _tile(self, tid: int, text: str, state: str) -> None:
        lab = self.tiles.get(tid)
        if lab is None:
            lab = QLabel()
            lab.setObjectName(f"tag_counter_{tid}")
            lab.setAlignment(Qt.AlignmentFlag.AlignCenter)
            lab.setMinimumWidth(150)
            self.tiles[tid] = lab
            k = len(self.tiles) - 1
            self._grid.addWidget(lab, k // 3, k % 3)
        colour = {"enough": OKABE_ITO["bluish_green"], "few": OKABE_ITO["orange"],
                  "none": OKABE_ITO["vermillion"]}.get(state, "#E0E0E0")
        lab.setText(text)
        lab.setStyleSheet(f"background: {colour}; color: #000000; border-radius: 3px; "
                          "padding: 3px;")
        self.states[tid] = state

    def show_outcome(self, outcome: dict) -> None:
        th = outcome.get("thresholds") or {}
        need_b = int(th.get("min_bone_samples", 10))
        need_h = int(th.get("min_heading_samples", 60))
        vision = outcome.get("method") == "vision"
        for t in outcome.get("trackers") or []:
            tid = int(t.get("tracker_id", 0))
            seg = str(t.get("segment", "")).replace("_", " ")
            nb, nh = int(t.get("num_samples", 0)), int(t.get("num_heading_samples", 0))
            if vision:
                head = f"tag {t.get('tag_id', tid - 1)} \u00b7 {seg}"
                body = f"{nb} frames with body, {nh} with IMU"
                ok = nb >= need_b and nh >= need_h
            else:
                head = f"tracker {tid} \u00b7 {seg}"
                body = f"{nb} still samples"
                ok = t.get("status") != "fail" and nb > 0
            state = "enough" if ok else ("none" if nb == 0 else "few")
            symbol = "\u2713" if ok else ("\u2715" if nb == 0 else "!")
            self._tile(tid, f"{head}\n{symbol} {body}", state)


# ------------------------------------------------------------------------------------------------
# pages
# ------------------------------------------------------------------------------------------------


class MethodPage(QWizardPage):
    def __init__(self, session_dir: str, method: str) -> None:
        super().__init__()
        self.setTitle("Calibrate: choose the method")
        self.setSubTitle(f"Session {session_dir}")
        self.group = QButtonGroup(self)
        lay = QVBoxLayout(self)
        self.buttons: dict[str, QRadioButton] = {}
        for m in CALIBRATION_METHODS:
            rb = QRadioButton(m.title)
            rb.setObjectName(f"method_{m.name}")
            f = rb.font()
            f.setBold(True)
            rb.setFont(f)
            self.group.addButton(rb)
            self.buttons[m.name] = rb
            note = QLabel(m.summary)
            note.setWordWrap(True)
            note.setContentsMargins(24, 0, 0, 6)
            lay.addWidget(rb)
            lay.addWidget(note)
        self.buttons.get(method, self.buttons["vision"]).setChecked(True)
        form = QFormLayout()
        self.from_t = QLineEdit()
        self.from_t.setObjectName("from_t")
        self.from_t.setPlaceholderText("empty: the take start; e.g. 12.5 (s) or an ISO UTC time")
        form.addRow("Applies from", self.from_t)
        lay.addLayout(form)
        lay.addStretch(1)

    @property
    def method(self) -> str:
        for name, rb in self.buttons.items():
            if rb.isChecked():
                return name
        return "auto"


class GuidancePage(QWizardPage):
    def __init__(self) -> None:
        super().__init__()
        self.setTitle("What to do")
        self.text = QLabel()
        self.text.setObjectName("guidance")
        self.text.setWordWrap(True)
        self.text.setTextFormat(Qt.TextFormat.RichText)
        self.text.setAlignment(Qt.AlignmentFlag.AlignTop)
        lay = QVBoxLayout(self)
        lay.addWidget(self.text, 1)

    def initializePage(self) -> None:  # noqa: N802 - Qt API
        m = next(x for x in CALIBRATION_METHODS if x.name == self.wizard().method_page.method)
        self.setSubTitle(m.title)
        steps = "".join(f"<li style='margin-bottom:6px'>{s}</li>" for s in m.steps)
        self.text.setText(f"<ol>{steps}</ol><p>Next runs the solve in the engine; it stores "
                          "a new calibration version of the session.</p>")


class SolvePage(QWizardPage):
    def __init__(self, watcher: JobWatcher, session_dir: str) -> None:
        super().__init__()
        self.watcher = watcher
        self.session_dir = session_dir
        self.setTitle("Solve")
        self.setSubTitle("The engine solves the calibration and checks every tracker.")
        self.outcome: dict | None = None
        self.job_id: int | None = None
        self.error: str | None = None
        self._asked: tuple | None = None
        self.progress = QProgressBar()
        self.progress.setObjectName("solve_progress")
        self.progress.setRange(0, 1000)
        self.state = QLabel("not started")
        self.state.setObjectName("solve_state")
        self.state.setWordWrap(True)
        self.retry = QPushButton("Solve again")
        self.retry.clicked.connect(self.solve)
        self.counters = TagCounters()
        self.counters_note = QLabel(
            "Counts are the frames the solve used (the tag seen together with a body estimate "
            "/ with an IMU sample); a tile turns green once a tag has enough.")
        self.counters_note.setWordWrap(True)
        self.counters_note.setStyleSheet("color: #444444;")
        self.table = QualityTable()
        row = QHBoxLayout()
        row.addWidget(self.progress, 1)
        row.addWidget(self.retry)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addWidget(self.state)
        lay.addWidget(self.counters)
        lay.addWidget(self.counters_note)
        lay.addWidget(self.table, 1)

    def initializePage(self) -> None:  # noqa: N802 - Qt API
        w = self.wizard()
        ask = (w.method_page.method, w.method_page.from_t.text().strip() or None)
        if ask != self._asked or self.outcome is None and self.job_id is None:
            self.solve()

    def solve(self) -> None:
        w = self.wizard()
        method, from_t = w.method_page.method, w.method_page.from_t.text().strip() or None
        self._asked = (method, from_t)
        self.outcome, self.error, self.job_id = None, None, None
        self.counters.reset(len(self.counters.tiles) or 9)
        self.table.setRowCount(0)
        self.progress.setRange(0, 0)
        self.state.setText("queueing the calibrate job\u2026")
        self.state.setStyleSheet("")
        self.retry.setEnabled(False)
        self.completeChanged.emit()
        cmd = msg.Calibrate(session=self.session_dir, method=method, from_t=from_t)
        self.watcher.submit(cmd, on_done=self._done, on_failed=self._failed,
                            on_change=self._changed)

    def _changed(self, ev: msg.JobEvent) -> None:
        self.job_id = ev.job_id
        if ev.state in ("queued", "running"):
            if ev.fraction is None:
                self.progress.setRange(0, 0)
            else:
                self.progress.setRange(0, 1000)
                self.progress.setValue(int(ev.fraction * 1000))
            self.state.setText(f"job {ev.job_id} {ev.state}: {ev.message or '...'}")

    def _done(self, ev: msg.JobEvent) -> None:
        res = ev.result or {}
        outcome = res.get("outcome")
        self.progress.setRange(0, 1000)
        self.progress.setValue(1000)
        self.retry.setEnabled(True)
        if not isinstance(outcome, dict):
            self._failed("the engine's calibrate result has no per-tracker outcome: "
                         + " / ".join(map(str, res.get("lines") or [])))
            return
        self.outcome = outcome
        st = str(outcome.get("status"))
        self.state.setText(f"calibration v{outcome.get('version')} ({outcome.get('method')}): "
                           f"{status_text(st)}" + ("" if st == "pass" else
                                                   ": see the reasons below"))
        self.state.setStyleSheet(f"background: {status_colour(st)}; color: #000000; "
                                 "padding: 4px; font-weight: bold;")
        self.counters.show_outcome(outcome)
        self.table.show_outcome(outcome)
        self.completeChanged.emit()

    def _failed(self, err: str) -> None:
        self.error = err
        self.progress.setRange(0, 1000)
        self.progress.setValue(0)
        self.retry.setEnabled(True)
        self.state.setText(f"\u2715 the calibration did not run: {err}")
        self.state.setStyleSheet(f"background: {OKABE_ITO['vermillion']}; color: #000000; "
                                 "padding: 4px;")
        self.completeChanged.emit()

    def isComplete(self) -> bool:  # noqa: N802 - Qt API
        return self.outcome is not None


class AcceptPage(QWizardPage):
    def __init__(self) -> None:
        super().__init__()
        self.setTitle("Accept")
        self.text = QLabel()
        self.text.setObjectName("accept_text")
        self.text.setWordWrap(True)
        self.text.setTextFormat(Qt.TextFormat.RichText)
        lay = QVBoxLayout(self)
        lay.addWidget(self.text)
        lay.addStretch(1)

    def initializePage(self) -> None:  # noqa: N802 - Qt API
        o = self.wizard().solve_page.outcome or {}
        st = str(o.get("status"))
        bad = [t.get("segment") for t in o.get("trackers") or [] if t.get("status") != "pass"]
        extra = (f"<p><b>Needs another look:</b> {', '.join(map(str, bad))}. You can accept "
                 "it anyway, or go Back and solve again after fixing the data.</p>" if bad
                 else "")
        notes = "".join(f"<li>{n}</li>" for n in o.get("notes") or [])
        self.text.setText(
            f"<p>Calibration <b>v{o.get('version')}</b> ({o.get('method')}) is "
            f"<b>{status_text(st)}</b> and stored as <code>{o.get('path')}</code>.</p>{extra}"
            + (f"<p>Notes:</p><ul>{notes}</ul>" if notes else "")
            + "<p>Accept makes it the session's calibration from then on (processing uses the "
              "newest version in force). Versions are kept: a later calibration supersedes "
              "this one.</p>")


class CalibrationWizard(QWizard):
    """Calibrate one session (module docstring). `calibrated(outcome)` on Accept."""

    calibrated = Signal(dict)
    """The accepted `CalibrationOutcome.to_dict()`."""

    def __init__(self, watcher: JobWatcher, session_dir: str, method: str = "vision",
                 parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("calibration_wizard")
        self.setWindowTitle("Calibrate session")
        self.setWizardStyle(QWizard.WizardStyle.ClassicStyle)
        self.setOption(QWizard.WizardOption.NoBackButtonOnLastPage, False)
        self.setButtonText(QWizard.WizardButton.FinishButton, "Accept")
        self.session_dir = session_dir
        self.method_page = MethodPage(session_dir, method)
        self.guidance_page = GuidancePage()
        self.solve_page = SolvePage(watcher, session_dir)
        self.accept_page = AcceptPage()
        for p in (self.method_page, self.guidance_page, self.solve_page, self.accept_page):
            self.addPage(p)
        self.setMinimumSize(760, 600)
        self.resize(860, 640)

    @property
    def outcome(self) -> dict | None:
        return self.solve_page.outcome

    def accept(self) -> None:
        if self.outcome is not None:
            self.calibrated.emit(self.outcome)
        super().accept()


# ------------------------------------------------------------------------------------------------
# recalibrate now
# ------------------------------------------------------------------------------------------------


class RecalibrateNow(QObject):
    """Mid-take recalibration: countdown while the subject holds an N-pose, then a pose
    `calibrate` job on the take from the moment `start` was called."""

    countdown = Signal(int)
    """Seconds left to hold still (HOLD_S … 1), then 0 when the job is queued."""
    finished = Signal(dict)
    """The new version's `CalibrationOutcome.to_dict()`."""
    failed = Signal(str)
    """One line: why no new version was made."""

    def __init__(self, watcher: JobWatcher, hold_s: int = HOLD_S,
                 parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.watcher = watcher
        self.hold_s = int(hold_s)
        self.busy = False
        self.last_command: msg.Calibrate | None = None
        self._left = 0
        self._session = ""
        self._from_s = 0.0
        self._timer = QTimer(self)
        self._timer.setInterval(1000)
        self._timer.timeout.connect(self._tick)

    def start(self, session_dir: str, from_s: float) -> bool:
        """Begin (False if one is already under way). `from_s`: seconds from the take start."""
        if self.busy:
            return False
        self.busy = True
        self._session, self._from_s = session_dir, max(0.0, float(from_s))
        self._left = self.hold_s
        self.countdown.emit(self._left)
        if self._left <= 0:
            self._queue()
        else:
            self._timer.start()
        return True

    def _tick(self) -> None:
        self._left -= 1
        if self._left > 0:
            self.countdown.emit(self._left)
            return
        self._timer.stop()
        self._queue()

    def _queue(self) -> None:
        self.countdown.emit(0)
        cmd = msg.Calibrate(session=self._session, method="pose", from_t=f"{self._from_s:.3f}")
        self.last_command = cmd

        def done(ev: msg.JobEvent) -> None:
            self.busy = False
            outcome = (ev.result or {}).get("outcome")
            if isinstance(outcome, dict):
                self.finished.emit(outcome)
            else:
                self.failed.emit("the calibrate job returned no outcome")

        def failed(err: str) -> None:
            self.busy = False
            self.failed.emit(err)

        self.watcher.submit(cmd, on_done=done, on_failed=failed)


def take_elapsed_s(state: msg.RecordingStateEvent | None, received_mono: float | None) -> float:
    """Seconds since the take started, from the last `recording_state` event and when it was
    received (monotonic s): elapsed_s plus the time since."""
    if state is None:
        return 0.0
    extra = 0.0 if received_mono is None else max(0.0, time.monotonic() - received_mono)
    return float(state.elapsed_s) + extra
