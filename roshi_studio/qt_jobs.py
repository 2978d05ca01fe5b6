"""Engine jobs in the studio: `JobWatcher` (queue a job, hear when it ends) and `JobsPanel` (every
job of this engine run: kind, what it works on, state, a progress bar, its message, cancel).

Jobs are the engine's long tasks (calibrate, check_calibration, process, export, retarget,
trim_session, split_session, write_rerun; docs/engine.md#jobs): a job command replies at once
with {"job_id"} and the engine sends a `job` event (`JobEvent`) whenever the job changes. The
studio computes nothing: it sends the command through the bridge and shows the events.

A `job` event can arrive before the reply that names its id (the engine queues the job before
it answers), so the watcher keeps the latest event of every job and settles a submission as
soon as it knows both. When the engine is lost, unfinished jobs are shown as lost (a new engine
does not know them; results written before stay on disk).
"""

from __future__ import annotations

import json
from dataclasses import replace
from typing import Callable

from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView, QHBoxLayout, QHeaderView, QLabel, QPlainTextEdit, QProgressBar,
    QPushButton, QSplitter, QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget,
)

from roshi_engine.service import messages as msg
from roshi_studio.display import GREY, OKABE_ITO

TERMINAL_STATES = frozenset({"done", "failed", "cancelled"})
"""Job states after which nothing changes."""
JOB_STATE_STYLES: dict[str, tuple[str, str]] = {
    "queued": ("\u2026", GREY),
    "running": ("\u25b6", OKABE_ITO["sky_blue"]),
    "done": ("\u2713", OKABE_ITO["bluish_green"]),
    "failed": ("\u2715", OKABE_ITO["vermillion"]),
    "cancelled": ("\u2013", GREY),
}
"""Job state → (symbol, colour); the state is always written out as well."""
JOB_COLUMNS = ("job", "kind", "on", "state", "progress", "message", "")
"""Columns of the jobs table (the last holds the cancel button)."""
LOST_MESSAGE = "the engine was lost; this job did not finish (a new engine does not know it)"

OnEvent = Callable[[msg.JobEvent], None]


def job_target(args: dict | None) -> str:
    """What a job works on, for the table: the session folder's name (or "3 sessions")."""
    a = args or {}
    if a.get("sessions"):
        s = list(a["sessions"])
        return _name(s[0]) if len(s) == 1 else f"{len(s)} sessions"
    return _name(str(a.get("session") or a.get("out") or ""))


def _name(path: str) -> str:
    return path.rstrip("/").rsplit("/", 1)[-1] or path


def short_error(err: str, session_dir: str | None) -> str:
    """An engine error without the session folder it starts with ("/path/S: has no …")."""
    if session_dir and err.startswith(f"{session_dir}: "):
        return err[len(session_dir) + 2:]
    return err


def job_summary(ev: msg.JobEvent) -> str:
    """The details of a job as text: its arguments, then its result lines (or error)."""
    out = [f"job {ev.job_id}: {ev.kind}, {ev.state}"]
    for k, v in (ev.args or {}).items():
        out.append(f"  {k}: {v}")
    if ev.error:
        out += ["", f"error: {ev.error}"]
    res = ev.result or {}
    if isinstance(res.get("lines"), list):
        out += [""] + [str(x) for x in res["lines"]]
    elif res:
        out += ["", json.dumps(res, indent=2, default=str)[:20000]]
    return "\n".join(out)


class _Pending:
    """Callbacks of one submission."""

    def __init__(self, on_done: OnEvent | None, on_failed: Callable[[str], None] | None,
                 on_change: OnEvent | None) -> None:
        self.on_done, self.on_failed, self.on_change = on_done, on_failed, on_change


class JobWatcher(QObject):
    """Queues engine jobs through the bridge and reports their events.

    `submit(command, on_done=, on_failed=, on_change=)`: `on_done(JobEvent)` once the job is
    done, `on_failed(one line)` if the command is refused or the job fails, is cancelled or
    is lost with the engine; `on_change(JobEvent)` on every event of that job.
    """

    changed = Signal(object)
    """A `JobEvent` of any job (also the synthetic "lost" ones)."""
    submitted = Signal(int, object)
    """(job_id, the command) once the engine accepted a job command."""

    def __init__(self, bridge, parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.bridge = bridge
        self.jobs: dict[int, msg.JobEvent] = {}
        """job id → its latest event (this engine run)."""
        self._pending: dict[int, _Pending] = {}
        bridge.job.connect(self.on_job)
        bridge.engine_connected.connect(lambda _s: self.refresh())
        bridge.engine_lost.connect(self._on_engine_lost)

    def submit(self, command: msg.JobCommand, *, on_done: OnEvent | None = None,
               on_failed: Callable[[str], None] | None = None,
               on_change: OnEvent | None = None) -> None:
        """Send a job command; callbacks as the class says."""
        def accepted(result: dict) -> None:
            jid = result.get("job_id")
            if not isinstance(jid, int):
                if on_failed is not None:
                    on_failed(f"the engine did not queue the job ({result})")
                return
            self._pending[jid] = _Pending(on_done, on_failed, on_change)
            self.submitted.emit(jid, command)
            ev = self.jobs.get(jid)
            if ev is not None:
                self._settle(ev)

        def refused(err: str) -> None:
            if on_failed is not None:
                on_failed(err)

        self.bridge.send(command, accepted, refused)

    def cancel(self, job_id: int) -> None:
        """Ask the engine to cancel a job (queued: dropped; running: stopped)."""
        self.bridge.send(msg.CancelJob(job_id=job_id), None,
                         lambda e: None)

    def refresh(self) -> None:
        """Re-read every job of this engine run (`list_jobs`)."""
        def done(result: dict) -> None:
            for body in result.get("jobs") or []:
                try:
                    self.on_job(msg.JobEvent.from_body(body))
                except msg.ProtocolError:
                    continue

        self.bridge.send(msg.ListJobs(), done, lambda _e: None)

    def active(self) -> list[msg.JobEvent]:
        """Jobs queued or running."""
        return [e for e in self.jobs.values() if e.state not in TERMINAL_STATES]

    def on_job(self, ev: msg.JobEvent) -> None:
        """Take one `job` event (from the bridge, or `list_jobs`)."""
        old = self.jobs.get(ev.job_id)
        if old is not None and old.state in TERMINAL_STATES and ev.state not in TERMINAL_STATES:
            return  # a stale list_jobs entry after the end
        self.jobs[ev.job_id] = ev
        self.changed.emit(ev)
        self._settle(ev)

    def _settle(self, ev: msg.JobEvent) -> None:
        p = self._pending.get(ev.job_id)
        if p is None:
            return
        if p.on_change is not None:
            p.on_change(ev)
        if ev.state not in TERMINAL_STATES:
            return
        del self._pending[ev.job_id]
        if ev.state == "done":
            if p.on_done is not None:
                p.on_done(ev)
        elif p.on_failed is not None:
            p.on_failed(ev.error or ev.message or ev.state)

    def _on_engine_lost(self, _reason: str) -> None:
        lost = [replace(e, state="failed", error=LOST_MESSAGE, message="engine lost")
                for e in self.active()]
        for ev in lost:
            self.jobs[ev.job_id] = ev
            self.changed.emit(ev)
            self._settle(ev)
        self.jobs.clear()  # the next engine numbers its jobs from 1 again
        self._pending.clear()


def _item(text: str, align_right: bool = False) -> QTableWidgetItem:
    it = QTableWidgetItem(text)
    it.setFlags(it.flags() & ~Qt.ItemFlag.ItemIsEditable)
    if align_right:
        it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
    return it


class JobsPanel(QWidget):
    """Every job of this engine run, newest on top, and the selected job's details."""

    message = Signal(str)
    """A one-line message for the status bar."""

    def __init__(self, watcher: JobWatcher, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.watcher = watcher
        self.rows: dict[tuple[int, int], int] = {}
        """(engine epoch, job id) → table row."""
        self._events: list[msg.JobEvent] = []
        self._keys: list[tuple[int, int]] = []
        self._epoch = 0
        self.summary = QLabel("no jobs yet: calibrate, process or export a session")
        self.summary.setObjectName("jobs_summary")
        self.clear_button = QPushButton("Clear finished")
        self.clear_button.clicked.connect(self.clear_finished)
        top = QHBoxLayout()
        top.addWidget(self.summary, 1)
        top.addWidget(self.clear_button)

        self.table = QTableWidget(0, len(JOB_COLUMNS))
        self.table.setObjectName("jobs_table")
        self.table.setHorizontalHeaderLabels(JOB_COLUMNS)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.verticalHeader().setVisible(False)
        self.table.verticalHeader().setDefaultSectionSize(self.fontMetrics().height() + 12)
        hh = self.table.horizontalHeader()
        hh.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        hh.setSectionResizeMode(4, QHeaderView.ResizeMode.Fixed)
        hh.setSectionResizeMode(5, QHeaderView.ResizeMode.Stretch)
        self.table.setColumnWidth(4, 150)
        self.table.itemSelectionChanged.connect(self._show_selected)
        self.details = QPlainTextEdit()
        self.details.setObjectName("job_details")
        self.details.setReadOnly(True)
        self.details.setPlaceholderText("select a job to see its arguments and result")
        split = QSplitter(Qt.Orientation.Vertical)
        split.addWidget(self.table)
        split.addWidget(self.details)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        split.setChildrenCollapsible(False)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 6, 6, 6)
        lay.addLayout(top)
        lay.addWidget(split, 1)
        watcher.changed.connect(self.on_job)
        watcher.bridge.engine_lost.connect(lambda _r: self._new_epoch())

    def _new_epoch(self) -> None:
        self._epoch += 1

    # -- rows ---------------------------------------------------------------------------------
    def on_job(self, ev: msg.JobEvent) -> None:
        """Show one job event (adds a row for a new job, newest on top)."""
        key = (self._epoch, ev.job_id)
        row = self.rows.get(key)
        if row is None:
            self.table.insertRow(0)
            self._events.insert(0, ev)
            self._keys.insert(0, key)
            self._reindex()
            row = 0
            bar = QProgressBar()
            bar.setObjectName(f"job_progress_{ev.job_id}")
            bar.setTextVisible(True)
            bar.setMaximumHeight(self.fontMetrics().height() + 6)
            self.table.setCellWidget(row, 4, bar)
            cancel = QPushButton("Cancel")
            cancel.setObjectName(f"job_cancel_{ev.job_id}")
            cancel.setToolTip("cancel this job (a queued job is dropped; a running one is "
                              "stopped and leaves no half-written output)")
            cancel.clicked.connect(lambda _=False, j=ev.job_id: self._cancel(j))
            self.table.setCellWidget(row, 6, cancel)
        else:
            self._events[row] = ev
        symbol, colour = JOB_STATE_STYLES.get(ev.state, ("?", GREY))
        text = short_error(ev.error, (ev.args or {}).get("session")) if ev.error else ev.message
        cells = (_item(str(ev.job_id), True), _item(ev.kind.replace("_", " ")),
                 _item(job_target(ev.args)), _item(f"{symbol} {ev.state}"),
                 None, _item(text))
        for c, it in enumerate(cells):
            if it is not None:
                self.table.setItem(row, c, it)
        state_item = self.table.item(row, 3)
        state_item.setBackground(_qcolor(colour))
        target = self.table.item(row, 2)
        target.setToolTip(json.dumps(ev.args or {}, default=str))
        if ev.error:
            self.table.item(row, 5).setToolTip(ev.error)
        bar = self.table.cellWidget(row, 4)
        if ev.state == "running" and ev.fraction is None:
            bar.setRange(0, 0)  # busy: no fraction known
        else:
            bar.setRange(0, 1000)
            frac = 1.0 if ev.state == "done" else (ev.fraction or 0.0)
            bar.setValue(int(round(frac * 1000)))
            bar.setFormat("" if ev.state in ("failed", "cancelled") else f"{frac * 100:.0f} %")
        self.table.cellWidget(row, 6).setEnabled(ev.state not in TERMINAL_STATES)
        self._update_summary()
        if self.selected_job() is not None and self.selected_job().job_id == ev.job_id:
            self._show_selected()

    def _update_summary(self) -> None:
        counts: dict[str, int] = {}
        for ev in self._events:
            counts[ev.state] = counts.get(ev.state, 0) + 1
        order = ("running", "queued", "done", "failed", "cancelled")
        self.summary.setText(", ".join(f"{counts[s]} {s}" for s in order if counts.get(s))
                             or "no jobs")

    def _cancel(self, job_id: int) -> None:
        self.watcher.cancel(job_id)
        self.message.emit(f"job {job_id}: cancelling")

    def clear_finished(self) -> None:
        """Remove the rows of jobs that ended."""
        for r in range(len(self._events) - 1, -1, -1):
            if self._events[r].state in TERMINAL_STATES:
                self.table.removeRow(r)
                del self._events[r]
                del self._keys[r]
        self._reindex()
        self._update_summary()

    def _reindex(self) -> None:
        self.rows = {k: r for r, k in enumerate(self._keys)}

    def row_of(self, job_id: int) -> int | None:
        """The table row of a job of the current engine run."""
        return self.rows.get((self._epoch, job_id))

    def selected_job(self) -> msg.JobEvent | None:
        rows = self.table.selectionModel().selectedRows()
        if not rows or rows[0].row() >= len(self._events):
            return None
        return self._events[rows[0].row()]

    def _show_selected(self) -> None:
        ev = self.selected_job()
        if ev is not None:
            self.details.setPlainText(job_summary(ev))

    @property
    def events(self) -> list[msg.JobEvent]:
        """The jobs shown, newest first."""
        return list(self._events)


def _qcolor(hex_rgb: str):
    from PySide6.QtGui import QColor
    c = QColor(hex_rgb)
    c.setAlpha(110)
    return c
