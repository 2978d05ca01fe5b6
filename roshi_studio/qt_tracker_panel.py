"""The tracker panel: one card per tracker and a summary line ("9/9 trackers, 100 Hz, 0.0% loss").

A card shows the tracker's segment, its state as a word, a symbol and an Okabe-Ito colour that
say the same thing, rate (Hz), packet loss (%), battery (with a LOW warning), signal (dBm), age
of the last sample, calibration state, the warnings in words, and a small orientation indicator
(the sensor's axes drawn from its quaternion). Identify (blink) and reset buttons send commands
through the bridge; they are disabled where the link cannot carry them (ASCII reference dongle).

Input: `TrackerStatus` objects (roshi_engine.link.registry) from `tracker_status` events.

Calibration on the cards: a line under the warnings shows the latest calibration result of the
tracker (`show_calibration`, from a `calibrate` job's outcome) or the drift/slip monitor's
verdict and suggestion (`show_monitor`, from a `check_calibration` job's report, the same as
`<session>/calibration/monitor.json`). The panel's tool row asks for the calibration wizard,
"Recalibrate now" (during a take) and a drift check; the main window runs them as engine jobs.
"""

from __future__ import annotations

from PySide6.QtCore import QPointF, QRectF, QSize, Qt, Signal
from PySide6.QtGui import QColor, QFont, QPainter, QPen
from PySide6.QtWidgets import (
    QFrame, QGridLayout, QHBoxLayout, QLabel, QPushButton, QScrollArea, QSizePolicy, QVBoxLayout,
    QWidget,
)

from roshi_engine.link.registry import LOW_BATTERY_PCT, TrackerStatus
from roshi_studio.display import (
    AXIS_COLOURS, OKABE_ITO, STATE_STYLES, fmt_opt, segment_label, sensor_axes_2d,
)

CARD_COLUMNS = 3
"""Cards per row at most (fewer when the panel is too narrow for three)."""
_ADVICE_STYLES: dict[str, tuple[str, str]] = {
    "pass": ("\u2713", OKABE_ITO["bluish_green"]), "ok": ("\u2713", OKABE_ITO["bluish_green"]),
    "warn": ("!", OKABE_ITO["orange"]), "watch": ("!", OKABE_ITO["orange"]),
    "fail": ("\u2715", OKABE_ITO["vermillion"]),
    "recalibrate": ("\u27f3", OKABE_ITO["vermillion"]),
    "busy": ("\u2026", "#D8D8D8"),
}
"""Calibration line status → (symbol, background)."""


def paint_axes(p: QPainter, centre: QPointF, radius: float,
               quat_wxyz: tuple[float, float, float, float] | None, *, labels: bool = True,
               dim: bool = False) -> None:
    """Draws the sensor's x/y/z axes (from R_Wi_S as wxyz) around `centre`, `radius` pixels
    long, far axes first; each axis in its colour and, if `labels`, with its letter. Without a
    quaternion draws a dashed circle and "?"."""
    p.save()
    p.setRenderHint(QPainter.RenderHint.Antialiasing, True)
    ring = QPen(QColor("#B0B0B0"), 1.0)
    if quat_wxyz is None:
        ring.setStyle(Qt.PenStyle.DashLine)
        p.setPen(ring)
        p.drawEllipse(centre, radius, radius)
        p.setPen(QColor("#707070"))
        p.drawText(QRectF(centre.x() - radius, centre.y() - radius, 2 * radius, 2 * radius),
                   Qt.AlignmentFlag.AlignCenter, "?")
        p.restore()
        return
    p.setPen(ring)
    p.drawEllipse(centre, radius, radius)
    font = QFont(p.font())
    font.setPixelSize(max(8, int(radius * 0.38)))
    font.setBold(True)
    p.setFont(font)
    for ax in sensor_axes_2d(quat_wxyz):
        colour = QColor(AXIS_COLOURS[ax.name])
        if dim:
            colour = QColor("#A0A0A0")
        # nearer axes are drawn thicker; an axis pointing at the viewer is a dot
        width = 2.0 + 1.2 * (ax.depth + 1.0)
        pen = QPen(colour, width)
        pen.setCapStyle(Qt.PenCapStyle.RoundCap)
        if ax.depth < 0:
            pen.setStyle(Qt.PenStyle.DashLine if ax.depth < -0.3 else Qt.PenStyle.SolidLine)
        p.setPen(pen)
        tip = QPointF(centre.x() + ax.dx * radius * 0.78, centre.y() + ax.dy * radius * 0.78)
        p.drawLine(centre, tip)
        if labels:
            lab = QPointF(centre.x() + ax.dx * radius * 0.98, centre.y() + ax.dy * radius * 0.98)
            p.setPen(colour)
            p.drawText(QRectF(lab.x() - 7, lab.y() - 7, 14, 14), Qt.AlignmentFlag.AlignCenter,
                       ax.name)
    p.restore()


class OrientationIndicator(QWidget):
    """A small widget drawing one tracker's sensor axes (front view of its own world frame)."""

    def __init__(self, parent: QWidget | None = None, size: int = 64) -> None:
        super().__init__(parent)
        self._quat: tuple[float, float, float, float] | None = None
        self._dim = False
        self.setFixedSize(size, size)
        self.setToolTip("sensor axes x/y/z seen from the front of the tracker's own world frame "
                        "(uncalibrated: not the bone)")

    def set_quat(self, quat_wxyz: tuple[float, float, float, float] | None,
                 dim: bool = False) -> None:
        """Show `quat_wxyz` (R_Wi_S, wxyz; None: unknown); `dim`: greyed (stale data)."""
        if quat_wxyz != self._quat or dim != self._dim:
            self._quat, self._dim = quat_wxyz, dim
            self.update()

    @property
    def quat(self) -> tuple[float, float, float, float] | None:
        return self._quat

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        p = QPainter(self)
        r = min(self.width(), self.height()) / 2.0 - 2.0
        paint_axes(p, QPointF(self.width() / 2.0, self.height() / 2.0), r, self._quat,
                   dim=self._dim)
        p.end()


def _value_label(text: str = "\u2013") -> QLabel:
    lab = QLabel(text)
    lab.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
    return lab


class TrackerCard(QFrame):
    """One tracker: segment, state, rate, loss, battery, signal, age, calibration, orientation;
    identify and reset buttons."""

    identify_requested = Signal(int)
    """Tracker id whose LED should blink."""
    reset_requested = Signal(int)
    """Tracker id whose IMU fusion should restart."""

    def __init__(self, tracker_id: int, segment: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.tracker_id = tracker_id
        self.setObjectName(f"tracker_card_{tracker_id}")
        self.setFrameShape(QFrame.Shape.StyledPanel)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)
        self.status: TrackerStatus | None = None
        self.stale = False

        self.title = QLabel()
        f = self.title.font()
        f.setBold(True)
        self.title.setFont(f)
        self.badge = QLabel()
        self.badge.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.badge.setMinimumWidth(64)
        head = QHBoxLayout()
        head.setContentsMargins(0, 0, 0, 0)
        head.addWidget(self.title, 1)
        head.addWidget(self.badge)

        self.orientation = OrientationIndicator(self, 58)
        self.rate = _value_label()
        self.loss = _value_label()
        self.battery = _value_label()
        self.signal = _value_label()
        self.age = _value_label()
        self.calibration = _value_label()
        grid = QGridLayout()
        grid.setContentsMargins(0, 0, 0, 0)
        grid.setHorizontalSpacing(5)
        grid.setVerticalSpacing(1)
        cells = (("rate", self.rate, 0, 0), ("loss", self.loss, 0, 2),
                 ("batt", self.battery, 1, 0), ("signal", self.signal, 1, 2),
                 ("age", self.age, 2, 0))
        tips = {"rate": "samples per second over the last 2 s",
                "loss": "packets lost over the last 2 s",
                "batt": "battery charge", "signal": "radio signal strength",
                "age": "time since the last sample"}
        for name, w, r, c in cells:
            key = QLabel(name)
            key.setStyleSheet("color: #555555;")
            key.setToolTip(tips[name])
            w.setToolTip(tips[name])
            grid.addWidget(key, r, c)
            grid.addWidget(w, r, c + 1)
        grid.setColumnStretch(1, 1)
        grid.setColumnStretch(3, 1)
        body = QHBoxLayout()
        body.setContentsMargins(0, 0, 0, 0)
        body.addWidget(self.orientation, 0, Qt.AlignmentFlag.AlignTop)
        body.addLayout(grid, 1)

        self.warnings = QLabel()
        self.warnings.setWordWrap(True)
        self.warnings.setStyleSheet("color: #7A3D00;")
        self.warnings.setFixedHeight(self.warnings.fontMetrics().height() + 2)
        self.advice = QLabel()
        self.advice.setObjectName("calibration_advice")
        self.advice.setFixedHeight(self.advice.fontMetrics().height() + 4)
        self.advice.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.advice_status: str | None = None
        """"pass"/"warn"/"fail" (calibration) or "ok"/"watch"/"recalibrate" (monitor)."""

        self.identify_button = QPushButton("Identify")
        self.identify_button.setObjectName("identify")
        self.identify_button.setToolTip("blink this tracker's LED for 2 s")
        self.identify_button.clicked.connect(lambda: self.identify_requested.emit(self.tracker_id))
        self.reset_button = QPushButton("Reset")
        self.reset_button.setObjectName("reset")
        self.reset_button.setToolTip("restart this tracker's IMU fusion")
        self.reset_button.clicked.connect(lambda: self.reset_requested.emit(self.tracker_id))
        buttons = QHBoxLayout()
        buttons.setContentsMargins(0, 0, 0, 0)
        buttons.addWidget(self.identify_button)
        buttons.addWidget(self.reset_button)
        buttons.addStretch(1)
        buttons.addWidget(self.calibration)
        self.calibration.setToolTip("calibration state of this tracker")

        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 5, 6, 5)
        lay.setSpacing(4)
        lay.addLayout(head)
        lay.addLayout(body)
        lay.addWidget(self.warnings)
        lay.addWidget(self.advice)
        lay.addLayout(buttons)
        self._set_title(segment)
        self._show_state("NEVER")
        self.set_commands_enabled(False, "not connected")

    # -- display ----------------------------------------------------------------------------
    def _set_title(self, segment: str) -> None:
        self.title.setText(f"{self.tracker_id}  {segment_label(segment)}")

    def _show_state(self, state: str, suffix: str = "") -> None:
        st = STATE_STYLES[state]
        bg = "#C8C8C8" if self.stale else st.colour
        self.badge.setText(f"{st.symbol} {st.word}{suffix}")
        self.badge.setToolTip(st.meaning + (" (last known: the engine is not answering)"
                                            if self.stale else ""))
        self.badge.setStyleSheet(f"background: {bg}; color: {st.text_colour}; border-radius: 3px;"
                                 " padding: 1px 6px; font-weight: bold;")

    @property
    def state_text(self) -> str:
        """The badge text, e.g. "✓ OK"."""
        return self.badge.text()

    def set_status(self, s: TrackerStatus) -> None:
        """Show one status (fresh: clears the stale mark)."""
        self.status = s
        self.stale = False
        self._render()

    def set_stale(self, stale: bool) -> None:
        """Mark the shown values as last known (engine lost) or fresh again."""
        if stale != self.stale:
            self.stale = stale
            self._render()

    def _render(self) -> None:
        s = self.status
        if s is None:
            return
        self._set_title(s.segment)
        self._show_state(s.state, " (stale)" if self.stale else "")
        self.rate.setText(f"{s.rate_hz:.1f} Hz" if s.samples_total else "\u2013")
        self.loss.setText(fmt_opt(s.loss_pct, ".1f", " %"))
        if s.battery_pct is None:
            self.battery.setText("\u2013")
            self.battery.setStyleSheet("")
        else:
            text = f"{s.battery_pct:.0f} %"
            if s.charging:
                text += " \u26a1"
            if s.battery_pct < LOW_BATTERY_PCT:
                self.battery.setText(text + " LOW")
                self.battery.setStyleSheet(f"background: {OKABE_ITO['orange']}; color: #000000;"
                                           " font-weight: bold; padding: 0 3px;")
            else:
                self.battery.setText(text)
                self.battery.setStyleSheet("")
        self.battery.setToolTip("" if s.battery_v is None else f"{s.battery_v:.2f} V")
        self.signal.setText(fmt_opt(s.rssi_dbm, ".0f", " dBm"))
        self.age.setText(fmt_opt(s.age_s, ".1f", " s"))
        self.calibration.setText(s.calibration)
        self.warnings.setText("; ".join(f"! {w}" for w in s.warnings))
        self.warnings.setToolTip("\n".join(s.warnings))
        self.orientation.set_quat(s.quat_wxyz, dim=self.stale or not s.connected)
        tip = f"tracker {s.tracker_id} ({s.segment}): {s.samples_total} samples"
        if s.lost_total:
            tip += f", {s.lost_total} lost"
        if s.firmware:
            tip += f", firmware {s.firmware}"
        self.setToolTip(tip)

    def set_advice(self, status: str | None, text: str, tooltip: str = "") -> None:
        """The calibration line: `status` picks symbol and colour (None clears it)."""
        self.advice_status = status
        if status is None:
            self.advice.setText("")
            self.advice.setStyleSheet("")
            self.advice.setToolTip("")
            return
        symbol, colour = _ADVICE_STYLES.get(status, ("?", "#C8C8C8"))
        full = f"{symbol} {text}"
        self.advice.setText(self.advice.fontMetrics().elidedText(
            full, Qt.TextElideMode.ElideRight, max(60, self.width() - 16)))
        self.advice.setToolTip(tooltip or full)
        self.advice.setStyleSheet(f"background: {colour}; color: #000000; border-radius: 3px;"
                                  " padding: 0 4px;")
        self._advice_full = full

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().resizeEvent(event)
        full = getattr(self, "_advice_full", "")
        if full and self.advice_status is not None:
            self.advice.setText(self.advice.fontMetrics().elidedText(
                full, Qt.TextElideMode.ElideRight, max(60, self.width() - 16)))

    def set_commands_enabled(self, enabled: bool, why: str = "") -> None:
        """Enable identify/reset, or disable them saying `why` in their tooltips."""
        for b, tip in ((self.identify_button, "blink this tracker's LED for 2 s"),
                       (self.reset_button, "restart this tracker's IMU fusion")):
            b.setEnabled(enabled)
            b.setToolTip(tip if enabled else f"{tip} (unavailable: {why})")

    def sizeHint(self) -> QSize:  # noqa: N802 - Qt API
        return QSize(290, super().sizeHint().height())


class TrackerPanel(QWidget):
    """The summary line and one `TrackerCard` per tracker (grid, scrolls if many)."""

    identify_requested = Signal(int)
    reset_requested = Signal(int)
    calibrate_requested = Signal()
    """The operator asked for the calibration wizard."""
    recalibrate_requested = Signal()
    """"Recalibrate now" (during a take)."""
    check_requested = Signal()
    """"Check drift": run the drift/slip monitor over the take."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.cards: dict[int, TrackerCard] = {}
        self.calibrate_button = QPushButton("Calibrate\u2026")
        self.calibrate_button.setObjectName("calibrate_wizard")
        self.calibrate_button.setToolTip("the calibration wizard for the take being recorded "
                                         "(or the last one)  [Ctrl+K]")
        self.calibrate_button.clicked.connect(self.calibrate_requested)
        self.recalibrate_button = QPushButton("Recalibrate now")
        self.recalibrate_button.setObjectName("recalibrate_now")
        self.recalibrate_button.setToolTip("during a take: hold an N-pose still; a pose "
                                           "calibration from this moment is solved  [Ctrl+R]")
        self.recalibrate_button.clicked.connect(self.recalibrate_requested)
        self.recalibrate_button.setEnabled(False)
        self.check_button = QPushButton("Check drift")
        self.check_button.setObjectName("check_drift")
        self.check_button.setToolTip("run the drift/slip monitor over the take; its suggestion "
                                     "shows on each card")
        self.check_button.clicked.connect(self.check_requested)
        self.check_button.setEnabled(False)
        self.calibrate_button.setEnabled(False)
        self.summary = QLabel("no tracker data yet: connect a dongle or start the virtual suit")
        self.summary.setObjectName("tracker_summary")
        f = self.summary.font()
        f.setPointSizeF(f.pointSizeF() * 1.15)
        f.setBold(True)
        self.summary.setFont(f)
        self.summary.setMinimumWidth(160)
        self.summary.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self._grid_host = QWidget()
        self._grid = QGridLayout(self._grid_host)
        self._grid.setContentsMargins(0, 0, 0, 0)
        self._grid.setSpacing(6)
        self._grid.setAlignment(Qt.AlignmentFlag.AlignTop)
        scroll = QScrollArea()
        scroll.setWidgetResizable(True)
        scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        scroll.setFrameShape(QFrame.Shape.NoFrame)
        scroll.setWidget(self._grid_host)
        self._scroll = scroll
        self._columns = CARD_COLUMNS
        head = QHBoxLayout()
        head.setContentsMargins(0, 0, 0, 0)
        head.addWidget(self.summary, 1)
        for b in (self.calibrate_button, self.recalibrate_button, self.check_button):
            head.addWidget(b)
        self.notice = QLabel()
        self.notice.setObjectName("calibration_notice")
        self.notice.setWordWrap(True)
        self.notice.setVisible(False)
        self.notice_status: str | None = None
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 6, 6, 6)
        lay.addLayout(head)
        lay.addWidget(self.notice)
        lay.addWidget(scroll, 1)
        self._commands = (False, "not connected")

    def set_statuses(self, statuses: tuple[TrackerStatus, ...] | list[TrackerStatus],
                     summary: str) -> None:
        """Show a `tracker_status` event: cards are added for trackers not seen before."""
        for s in statuses:
            card = self.cards.get(s.tracker_id)
            if card is None:
                card = self._add_card(s.tracker_id, s.segment)
            card.set_status(s)
        self.summary.setText(summary)

    def _add_card(self, tracker_id: int, segment: str) -> TrackerCard:
        card = TrackerCard(tracker_id, segment)
        card.identify_requested.connect(self.identify_requested)
        card.reset_requested.connect(self.reset_requested)
        card.set_commands_enabled(*self._commands)
        self.cards[tracker_id] = card
        self._relayout(force=True)
        return card

    def columns_for(self, width: int) -> int:
        """Card columns that fit in `width` pixels (1..CARD_COLUMNS)."""
        if not self.cards:
            return CARD_COLUMNS
        card_w = max(c.minimumSizeHint().width() for c in self.cards.values())
        gap = self._grid.horizontalSpacing()
        n = (width + gap) // max(1, card_w + gap)
        return max(1, min(CARD_COLUMNS, int(n)))

    def _relayout(self, force: bool = False) -> None:
        m = self.layout().contentsMargins()
        width = (self.width() - m.left() - m.right()
                 - self._scroll.verticalScrollBar().sizeHint().width())
        cols = self.columns_for(width)
        if not force and cols == self._columns:
            return
        self._columns = cols
        for w in self.cards.values():
            self._grid.removeWidget(w)
        for i, tid in enumerate(sorted(self.cards)):
            self._grid.addWidget(self.cards[tid], i // cols, i % cols)
        for c in range(CARD_COLUMNS):
            self._grid.setColumnStretch(c, 1 if c < cols else 0)

    def resizeEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().resizeEvent(event)
        self._relayout()

    def set_stale(self, stale: bool) -> None:
        """Mark every card as last known (engine lost) or fresh."""
        for c in self.cards.values():
            c.set_stale(stale)
        f = self.summary.font()
        f.setItalic(stale)
        self.summary.setFont(f)

    def set_commands_enabled(self, enabled: bool, why: str = "") -> None:
        """Enable identify/reset on every card (or disable, saying why)."""
        self._commands = (enabled, why)
        for c in self.cards.values():
            c.set_commands_enabled(enabled, why)

    def set_calibration_actions(self, *, take: bool, recording: bool) -> None:
        """Enable the tool row: wizard and drift check need a take (recording or the last
        one), Recalibrate now needs a take being recorded."""
        self.calibrate_button.setEnabled(take)
        self.check_button.setEnabled(take)
        self.recalibrate_button.setEnabled(recording)

    def card_for_segment(self, segment: str) -> TrackerCard | None:
        for c in self.cards.values():
            if c.status is not None and c.status.segment == segment:
                return c
        return None

    def _card_for(self, tracker_id: int | None, segment: str) -> TrackerCard | None:
        return self.card_for_segment(segment) or (self.cards.get(tracker_id)
                                                  if tracker_id is not None else None)

    def show_calibration(self, outcome: dict) -> None:
        """Show a `calibrate` job's outcome (`CalibrationOutcome.to_dict()`) on the cards."""
        v, method = outcome.get("version"), outcome.get("method")
        for t in outcome.get("trackers") or []:
            card = self._card_for(t.get("tracker_id"), str(t.get("segment", "")))
            if card is None:
                continue
            st = str(t.get("status", "?"))
            reasons = "; ".join(t.get("reasons") or [])
            text = f"calibration v{v} ({method}): {st}" + (f": {reasons}" if reasons else "")
            card.set_advice(st, text)

    def show_monitor(self, report: dict) -> None:
        """Show a drift/slip monitor report (`check_calibration` job's `report`, the content
        of calibration/monitor.json) on the cards: status and the monitor's suggestion."""
        for seg, v in (report.get("trackers") or {}).items():
            card = self._card_for(v.get("tracker_id"), str(seg))
            if card is None:
                continue
            st = str(v.get("status", "?"))
            if st == "ok":
                card.set_advice("ok", "drift monitor: ok")
                continue
            since = v.get("since_s")
            when = f" from {since:.0f} s" if isinstance(since, (int, float)) else ""
            hint = str(v.get("suggestion") or "")
            if hint.startswith(f"{seg}: "):
                hint = hint[len(seg) + 2:]
            card.set_advice(st, f"{st}{when}: {hint}".rstrip(": "),
                            f"drift/slip monitor: {st}{when}, residual "
                            f"{v.get('residual_deg')}\u00b0 (v{v.get('version')})\n"
                            f"{v.get('suggestion') or ''}")

    def show_notice(self, text: str, status: str = "busy") -> None:
        """One line above the cards about a calibration job ("hold an N-pose still… 3", a
        failure and why); `status` picks symbol and colour ("busy", "pass", "fail", ...)."""
        symbol, colour = _ADVICE_STYLES.get(status, ("?", "#C8C8C8"))
        self.notice.setText(f"{symbol} {text}")
        self.notice.setToolTip(text)
        self.notice.setStyleSheet(f"background: {colour}; color: #000000; border-radius: 3px;"
                                  " padding: 3px 6px; font-weight: bold;")
        self.notice_status = status
        self.notice.setVisible(True)

    def clear_notice(self) -> None:
        self.notice.setVisible(False)
        self.notice_status = None

    def show_busy(self, text: str) -> None:
        """`show_notice` with the busy style."""
        self.show_notice(text, "busy")

    def ok_count(self) -> int:
        """Cards whose tracker is in state OK (and not stale)."""
        return sum(1 for c in self.cards.values()
                   if c.status is not None and c.status.state == "OK" and not c.stale)
