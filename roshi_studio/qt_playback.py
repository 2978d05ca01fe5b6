"""Playback of a recorded session: a timeline scrubber over the take (markers, tracker gaps and
calibration versions drawn on it), a skeleton view of the processed body motion, plots synced
to the scrubber, and "Open in Rerun".

The processed motion is read from `<session>/pose/<method>/pose.npz` (`load_pose_track`,
`np.load(allow_pickle=False)`: reading a file, not computing): `t_ns` (T,) int64 UTC,
`joints_world` (T, 22, 3) metres in the SLAM world (Z up), `valid` (T,) bool, `contacts`
(T, 21) in [0, 1] (joints 1..21). The skeleton view is plain QPainter (an orthographic view
about the world Z axis, dragged to turn), so it works everywhere, offscreen included; an
optional OpenGL view (pyqtgraph.opengl) is offered only where the platform has OpenGL
(`gl_available`), never offscreen.

The timeline's inputs come from the engine: the session's `list_sessions` entry (take start and
stop, calibration versions {version, method, applies_from_utc_ns, status}) and its
`session_info` (markers {t_utc_ns, label}; per tracker `gaps` [[start_ns, end_ns], ...]).
"Open in Rerun" queues a `write_rerun` job (spawn=True opens the viewer; tests use
`rerun_spawn = False` and check the .rrd).

Keys (while the playback tab has the focus): K play/pause, ←/→ one frame, Shift+←/→ one second,
Home/End, [ and ] previous/next marker.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PySide6.QtCore import QPointF, QRectF, QSize, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QColor, QFont, QKeySequence, QPainter, QPen
from PySide6.QtWidgets import (
    QCheckBox, QComboBox, QHBoxLayout, QLabel, QPushButton, QSizePolicy, QSplitter, QVBoxLayout,
    QWidget,
)

from roshi_engine.body.topology import JOINT_NAMES, PARENTS
from roshi_engine.service import messages as msg
from roshi_studio.display import GREY, OKABE_ITO, SERIES_COLOURS

POSE_FILE = "pose.npz"
"""The pose result inside `<session>/pose/<method>/`."""
FOOT_CONTACT_INDEX = {"left foot": 9, "right foot": 10}
"""Contact columns (joints 1..21 → index j-1) of the feet (SMPL joints 10, 11)."""
PLOT_JOINTS = ("pelvis", "head", "left_foot", "right_foot")
"""Joints whose height is plotted."""
PLAY_TICK_MS = 33
"""Playback timer interval (ms)."""


@dataclass(frozen=True)
class PoseTrack:
    """A processed body motion as read from pose.npz (arrays as stored)."""

    method: str
    t_ns: np.ndarray
    """(T,) int64 UTC ns."""
    joints_world: np.ndarray
    """(T, 22, 3) float32 metres, SLAM world, Z up."""
    valid: np.ndarray
    """(T,) bool."""
    contacts: np.ndarray | None
    """(T, 21) float32 in [0, 1] or None."""
    path: str

    @property
    def num_frames(self) -> int:
        return int(self.t_ns.shape[0])

    def frame_at(self, t_ns: int) -> int:
        """Index of the last frame at/before `t_ns` (clamped to the track)."""
        if self.num_frames == 0:
            return 0
        k = int(np.searchsorted(self.t_ns, int(t_ns), side="right")) - 1
        return min(max(k, 0), self.num_frames - 1)


def pose_path(session_dir: str, method: str) -> Path:
    return Path(session_dir) / "pose" / method / POSE_FILE


def load_pose_track(session_dir: str, method: str) -> PoseTrack:
    """Read `<session>/pose/<method>/pose.npz` (no pickles). ValueError naming the file and
    key if it lacks what playback needs."""
    path = pose_path(session_dir, method)
    with np.load(path, allow_pickle=False) as z:
        for key in ("t_ns", "joints_world"):
            if key not in z.files:
                raise ValueError(f"{path}: missing array {key!r}")
        t = np.asarray(z["t_ns"], np.int64)
        j = np.asarray(z["joints_world"], np.float32)
        valid = np.asarray(z["valid"], bool) if "valid" in z.files else np.ones(t.shape, bool)
        contacts = np.asarray(z["contacts"], np.float32) if "contacts" in z.files else None
    if j.ndim != 3 or j.shape[1:] != (len(JOINT_NAMES), 3) or j.shape[0] != t.shape[0]:
        raise ValueError(f"{path}: joints_world has shape {j.shape}, expected "
                         f"({t.shape[0]}, {len(JOINT_NAMES)}, 3)")
    return PoseTrack(method, t, j, valid, contacts, str(path))


def gl_available() -> tuple[bool, str]:
    """(usable, reason): OpenGL views need a platform with OpenGL (not offscreen/minimal) and
    pyqtgraph.opengl (PyOpenGL)."""
    from PySide6.QtGui import QGuiApplication
    name = QGuiApplication.platformName()
    if name in ("offscreen", "minimal", "vnc"):
        return False, f"the Qt platform '{name}' has no OpenGL"
    try:
        import pyqtgraph.opengl  # noqa: F401
    except Exception as e:  # noqa: BLE001 - ImportError or a GL library failing to load
        return False, f"pyqtgraph.opengl unavailable ({type(e).__name__}: {e})"
    return True, ""


def front_azimuth_deg(track: PoseTrack) -> float:
    """View azimuth (deg about world Z) that shows the body from the front on average: the
    screen's right is the subject's left (mean left-hip minus right-hip direction)."""
    j = track.joints_world
    ok = track.valid if track.valid.any() else np.ones(track.num_frames, bool)
    d = (j[ok, JOINT_NAMES.index("left_hip")] - j[ok, JOINT_NAMES.index("right_hip")])
    v = np.nanmean(d[:, :2], axis=0) if d.size else np.array([1.0, 0.0])
    if not np.all(np.isfinite(v)) or float(np.hypot(*v)) < 1e-9:
        return 0.0
    return float(np.degrees(np.arctan2(v[1], v[0])))


_LEFT = {n for n in JOINT_NAMES if n.startswith("left")}
_RIGHT = {n for n in JOINT_NAMES if n.startswith("right")}


def bone_colour(child: int) -> str:
    """Left limbs blue, right limbs orange, the spine black (with a legend, never alone)."""
    name = JOINT_NAMES[child]
    if name in _LEFT:
        return OKABE_ITO["blue"]
    if name in _RIGHT:
        return OKABE_ITO["orange"]
    return "#303030"


# ------------------------------------------------------------------------------------------------
# the timeline
# ------------------------------------------------------------------------------------------------


class Timeline(QWidget):
    """The take from start to stop: calibration versions as bands, tracker gaps as red
    ticks, markers as flags, the processed span, and a cursor dragged with the mouse."""

    position_changed = Signal(object)
    """The cursor moved (UTC ns), by the mouse or `set_position`."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("timeline")
        self.setMinimumHeight(92)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Fixed)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.t0_ns = 0
        self.t1_ns = 1
        self.position_ns = 0
        self.markers: list[tuple[int, str]] = []
        self.gaps: list[tuple[int, int, str]] = []
        self.calibrations: list[dict] = []
        self.processed: tuple[int, int] | None = None
        self.processed_label = "processed"

    def sizeHint(self) -> QSize:  # noqa: N802 - Qt API
        return QSize(800, 92)

    def set_take(self, t0_ns: int, t1_ns: int) -> None:
        self.t0_ns, self.t1_ns = int(t0_ns), max(int(t1_ns), int(t0_ns) + 1)
        self.position_ns = min(max(self.position_ns, self.t0_ns), self.t1_ns)
        self.update()

    def set_annotations(self, *, markers=(), gaps=(), calibrations=(), processed=None,
                        processed_label: str = "processed") -> None:
        self.processed_label = processed_label
        self.markers = [(int(t), str(label)) for t, label in markers]
        self.gaps = [(int(a), int(b), str(s)) for a, b, s in gaps]
        self.calibrations = sorted((dict(c) for c in calibrations),
                                   key=lambda c: int(c.get("applies_from_utc_ns") or 0))
        self.processed = processed
        self.update()

    def set_position(self, t_ns: int, emit: bool = False) -> None:
        t = min(max(int(t_ns), self.t0_ns), self.t1_ns)
        if t != self.position_ns:
            self.position_ns = t
            self.update()
        if emit:
            self.position_changed.emit(t)

    # -- geometry -----------------------------------------------------------------------------
    def _bar(self) -> QRectF:
        return QRectF(10.0, 22.0, max(10.0, self.width() - 20.0), 40.0)

    def x_of(self, t_ns: int) -> float:
        r = self._bar()
        f = (int(t_ns) - self.t0_ns) / max(1, self.t1_ns - self.t0_ns)
        return r.left() + min(max(f, 0.0), 1.0) * r.width()

    def t_of(self, x: float) -> int:
        r = self._bar()
        f = min(max((x - r.left()) / max(1.0, r.width()), 0.0), 1.0)
        return int(self.t0_ns + round(f * (self.t1_ns - self.t0_ns)))

    def describe(self, x: float) -> str:
        """What lies under screen x: the time, the calibration in force, gaps and markers
        nearby (the tooltip)."""
        t = self.t_of(x)
        lines = [f"{(t - self.t0_ns) / 1e9:.2f} s from the take start"]
        cal = [c for c in self.calibrations if int(c.get("applies_from_utc_ns") or 0) <= t]
        lines.append(f"calibration v{cal[-1].get('version')} ({cal[-1].get('method')}, "
                     f"{cal[-1].get('status')})" if cal else "no calibration in force")
        if self.processed is not None:
            inside = self.processed[0] <= t <= self.processed[1]
            lines.append("processed" if inside else "not processed here")
        tol = (self.t1_ns - self.t0_ns) * 6.0 / max(1.0, self._bar().width())
        for a, b, seg in self.gaps:
            if a - tol <= t <= b + tol:
                lines.append(f"gap: {seg.replace('_', ' ')}, {(b - a) / 1e9:.2f} s")
        for tm, label in self.markers:
            if abs(tm - t) <= tol:
                lines.append(f"marker: {label}")
        lines.append("(click or drag to scrub)")
        return "\n".join(lines)

    def event(self, e) -> bool:
        from PySide6.QtCore import QEvent
        from PySide6.QtWidgets import QToolTip
        if e.type() == QEvent.Type.ToolTip:
            QToolTip.showText(e.globalPos(), self.describe(e.pos().x()), self)
            return True
        return super().event(e)

    def mousePressEvent(self, e) -> None:  # noqa: N802 - Qt API
        if e.button() == Qt.MouseButton.LeftButton:
            self.set_position(self.t_of(e.position().x()), emit=True)

    def mouseMoveEvent(self, e) -> None:  # noqa: N802 - Qt API
        if e.buttons() & Qt.MouseButton.LeftButton:
            self.set_position(self.t_of(e.position().x()), emit=True)

    # -- painting -----------------------------------------------------------------------------
    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing, True)
        p.fillRect(self.rect(), QColor("#FFFFFF"))
        r = self._bar()
        small = QFont(self.font())
        small.setPixelSize(11)
        p.setFont(small)
        # calibration versions: a band from each version's start to the next one's
        band = QRectF(r.left(), r.top(), r.width(), 14.0)
        p.fillRect(band, QColor("#EEEEEE"))
        palette = (OKABE_ITO["sky_blue"], OKABE_ITO["yellow"], OKABE_ITO["reddish_purple"],
                   OKABE_ITO["bluish_green"])
        for i, c in enumerate(self.calibrations):
            a = max(int(c.get("applies_from_utc_ns") or self.t0_ns), self.t0_ns)
            b = (int(self.calibrations[i + 1].get("applies_from_utc_ns") or self.t1_ns)
                 if i + 1 < len(self.calibrations) else self.t1_ns)
            xa, xb = self.x_of(a), self.x_of(b)
            colour = QColor(palette[i % len(palette)])
            p.fillRect(QRectF(xa, band.top(), max(1.0, xb - xa), band.height()), colour)
            p.setPen(QColor("#000000"))
            p.drawText(QRectF(xa + 3, band.top(), max(1.0, xb - xa - 4), band.height()),
                       Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft,
                       f"v{c.get('version')} {c.get('method', '')} {c.get('status', '')}")
        if not self.calibrations:
            p.setPen(QColor("#606060"))
            p.drawText(band.adjusted(3, 0, 0, 0), Qt.AlignmentFlag.AlignVCenter,
                       "not calibrated")
        # processed span and the take
        take = QRectF(r.left(), r.top() + 16.0, r.width(), 12.0)
        p.fillRect(take, QColor("#F4F4F4"))
        if self.processed is not None:
            xa, xb = self.x_of(self.processed[0]), self.x_of(self.processed[1])
            p.fillRect(QRectF(xa, take.top(), max(1.0, xb - xa), take.height()),
                       QColor("#C8C8C8"))
            p.setPen(QColor("#202020"))
            p.drawText(QRectF(xa + 3, take.top() - 1, max(1.0, xb - xa - 4), take.height() + 2),
                       Qt.AlignmentFlag.AlignVCenter, self.processed_label)

        # gaps: red ticks in their own lane
        lane = QRectF(r.left(), r.top() + 30.0, r.width(), 10.0)
        p.fillRect(lane, QColor("#FAFAFA"))
        for a, b, _seg in self.gaps:
            xa, xb = self.x_of(a), self.x_of(b)
            p.fillRect(QRectF(xa, lane.top(), max(2.0, xb - xa), lane.height()),
                       QColor(OKABE_ITO["vermillion"]))
        p.setPen(QColor("#505050"))
        p.drawText(lane.adjusted(3, -2, -3, 2),
                   Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter,
                   f"{len(self.gaps)} tracker gap{'s' if len(self.gaps) != 1 else ''}"
                   if self.gaps else "no tracker gaps")
        p.setPen(QPen(QColor("#909090"), 1.0))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.drawRect(r)
        # markers: flags above the bar
        p.setPen(QPen(QColor("#000000"), 1.0))
        for t, label in self.markers:
            x = self.x_of(t)
            p.drawLine(QPointF(x, 4.0), QPointF(x, r.bottom()))
            p.fillRect(QRectF(x, 4.0, 7.0, 7.0), QColor(OKABE_ITO["blue"]))
            p.drawText(QRectF(x + 9, 0.0, 160.0, 16.0), Qt.AlignmentFlag.AlignVCenter, label)
        # time axis
        p.setPen(QColor("#404040"))
        dur = (self.t1_ns - self.t0_ns) / 1e9
        step = _nice_step(dur / max(1.0, r.width() / 90.0))
        k = 0.0
        while k <= dur + 1e-9:
            x = self.x_of(self.t0_ns + int(k * 1e9))
            p.drawLine(QPointF(x, r.bottom()), QPointF(x, r.bottom() + 4))
            p.drawText(QRectF(x - 30, r.bottom() + 4, 60, 14), Qt.AlignmentFlag.AlignHCenter,
                       f"{k:g} s")
            k += step
        # cursor
        x = self.x_of(self.position_ns)
        pen = QPen(QColor(OKABE_ITO["vermillion"]), 2.0)
        p.setPen(pen)
        p.drawLine(QPointF(x, 2.0), QPointF(x, r.bottom() + 2))
        p.end()


def _nice_step(raw: float) -> float:
    """1, 2 or 5 × 10^k not smaller than `raw` (tick spacing, s)."""
    if raw <= 0 or not math.isfinite(raw):
        return 1.0
    e = 10 ** math.floor(math.log10(raw))
    for m in (1, 2, 5, 10):
        if m * e >= raw:
            return m * e
    return 10 * e


# ------------------------------------------------------------------------------------------------
# the skeleton
# ------------------------------------------------------------------------------------------------


class SkeletonView(QWidget):
    """The body at one frame, drawn with QPainter: an orthographic view about the world Z
    axis (drag horizontally to turn), centred on the pelvis, with the floor line."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("skeleton_view")
        self.setFocusPolicy(Qt.FocusPolicy.ClickFocus)
        self.setMinimumSize(260, 260)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.track: PoseTrack | None = None
        self.frame = 0
        self.azimuth_deg = 0.0
        self.floor_z: float | None = None
        self.note = "no processed motion: process the session (Sessions \u2192 Process)"
        self._drag_x: float | None = None
        self.paints = 0

    def sizeHint(self) -> QSize:  # noqa: N802 - Qt API
        return QSize(420, 420)

    def set_track(self, track: PoseTrack | None, note: str = "") -> None:
        self.track = track
        self.frame = 0
        if note:
            self.note = note
        if track is not None and track.num_frames:
            ok = track.valid if track.valid.any() else np.ones(track.num_frames, bool)
            self.floor_z = float(np.nanmin(track.joints_world[ok][:, :, 2]))
            self.azimuth_deg = front_azimuth_deg(track) % 360
        self.update()

    def set_frame(self, k: int) -> None:
        if k != self.frame:
            self.frame = k
            self.update()

    def mousePressEvent(self, e) -> None:  # noqa: N802 - Qt API
        self._drag_x = e.position().x()

    def mouseMoveEvent(self, e) -> None:  # noqa: N802 - Qt API
        if self._drag_x is not None:
            self.azimuth_deg = (self.azimuth_deg + (e.position().x() - self._drag_x) * 0.5) % 360
            self._drag_x = e.position().x()
            self.update()

    def mouseReleaseEvent(self, e) -> None:  # noqa: N802 - Qt API
        self._drag_x = None

    def project(self, p_world: np.ndarray, centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) world points → ((N, 2) screen px, (N,) depth away from the viewer, m).
        Screen right is the world direction at `azimuth_deg` about Z (the subject's left in
        a front view); screen up is world Z."""
        a = math.radians(self.azimuth_deg)
        d = p_world - centre
        sx = math.cos(a) * d[:, 0] + math.sin(a) * d[:, 1]
        depth = -math.sin(a) * d[:, 0] + math.cos(a) * d[:, 1]
        h = self.height() - 40.0
        scale = h / 2.1  # about 2 m fit in the view
        x = self.width() / 2.0 + sx * scale
        y = 22.0 + h * 0.5 - d[:, 2] * scale
        return np.stack([x, y], axis=1), depth

    def paintEvent(self, event) -> None:  # noqa: N802 - Qt API
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing, True)
        p.fillRect(self.rect(), QColor("#FFFFFF"))
        bold = QFont(self.font())
        bold.setBold(True)
        p.setFont(bold)
        p.setPen(QColor("#000000"))
        tr = self.track
        if tr is None or tr.num_frames == 0:
            p.drawText(QRectF(10, 8, self.width() - 20, self.height() - 16),
                       Qt.AlignmentFlag.AlignCenter | Qt.TextFlag.TextWordWrap, self.note)
            p.end()
            self.paints += 1
            return
        k = min(self.frame, tr.num_frames - 1)
        j = tr.joints_world[k].astype(np.float64)
        valid = bool(tr.valid[k])
        p.drawText(QRectF(8, 4, self.width() - 16, 18), Qt.AlignmentFlag.AlignLeft,
                   f"{tr.method}: frame {k + 1}/{tr.num_frames}"
                   + ("" if valid else " (invalid: no input)"))
        p.setFont(self.font())
        p.setPen(QColor("#404040"))
        p.drawText(QRectF(8, self.height() - 20, self.width() - 16, 18),
                   Qt.AlignmentFlag.AlignLeft,
                   f"view {self.azimuth_deg:.0f}\u00b0 (drag to turn) \u00b7 subject's left "
                   "blue, right orange")
        centre = np.array([j[0, 0], j[0, 1], (j[0, 2] if self.floor_z is None
                                              else self.floor_z + 0.95)])
        xy, depth = self.project(j, centre)
        if self.floor_z is not None:
            a = math.radians(self.azimuth_deg)
            side = 0.8 * np.array([math.cos(a), math.sin(a), 0.0])  # along the screen's right
            foot = np.array([centre[0], centre[1], self.floor_z])
            fl, _ = self.project(np.stack([foot - side, foot + side]), centre)
            p.setPen(QPen(QColor("#A0A0A0"), 1.5, Qt.PenStyle.DashLine))
            p.drawLine(QPointF(*fl[0]), QPointF(*fl[1]))
        order = sorted(range(1, len(PARENTS)), key=lambda c: -depth[c])  # far bones first
        for c in order:
            par = PARENTS[c]
            if par < 0:
                continue
            colour = QColor(bone_colour(c))
            if not valid:
                colour = QColor(GREY)
            pen = QPen(colour, 5.0 if depth[c] <= 0 else 3.5)  # nearer bones thicker
            pen.setCapStyle(Qt.PenCapStyle.RoundCap)
            p.setPen(pen)
            p.drawLine(QPointF(*xy[par]), QPointF(*xy[c]))
        p.setPen(Qt.PenStyle.NoPen)
        for i in range(len(PARENTS)):
            p.setBrush(QColor("#202020"))
            p.drawEllipse(QPointF(*xy[i]), 3.0, 3.0)
        p.end()
        self.paints += 1


class GLSkeletonView(QWidget):
    """The same skeleton in an OpenGL 3D view (pyqtgraph.opengl); only built where
    `gl_available()` says so."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        import pyqtgraph.opengl as gl
        self.view = gl.GLViewWidget()
        self.view.setObjectName("gl_skeleton")
        self.view.setCameraPosition(distance=3.5, elevation=12, azimuth=-90)
        from PySide6.QtGui import QVector3D
        self.view.setBackgroundColor("w")
        self.view.setCameraPosition(pos=QVector3D(0.0, 0.0, 0.9))
        grid = gl.GLGridItem(color=(110, 110, 110, 255))
        grid.setSize(4, 4)
        grid.setSpacing(0.5, 0.5)
        self.view.addItem(grid)
        self.bones = gl.GLLinePlotItem(mode="lines", width=3.0, antialias=True)
        self.points = gl.GLScatterPlotItem(size=6.0, color=(0.1, 0.1, 0.1, 1.0))
        self.view.addItem(self.bones)
        self.view.addItem(self.points)
        self._grid = grid
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.view)
        self.track: PoseTrack | None = None
        self._floor = 0.0
        self._colours = np.array([QColor(bone_colour(c)).getRgbF() for c in range(1, 22)
                                  for _ in (0, 1)], np.float32)

    def set_track(self, track: PoseTrack | None) -> None:
        self.track = track
        if track is not None and track.num_frames:
            self._floor = float(np.nanmin(track.joints_world[:, :, 2]))
            # pyqtgraph's azimuth 0 looks along -x (screen right = +y): front view = left + 0
            self.view.setCameraPosition(azimuth=front_azimuth_deg(track) - 90.0)
        self.set_frame(0)

    def set_frame(self, k: int) -> None:
        tr = self.track
        if tr is None or tr.num_frames == 0:
            return
        j = tr.joints_world[min(k, tr.num_frames - 1)].astype(np.float32)
        c = np.array([j[0, 0], j[0, 1], self._floor], np.float32)
        j = j - c
        seg = np.stack([np.stack([j[PARENTS[i]], j[i]]) for i in range(1, 22)]).reshape(-1, 3)
        self.bones.setData(pos=seg, color=self._colours)
        self.points.setData(pos=j)


# ------------------------------------------------------------------------------------------------
# the playback tab
# ------------------------------------------------------------------------------------------------


def _legend_title(title: str, names: list[str], first_colour: int) -> str:
    """A plot title that is also its legend: each series' name in its colour, solid or
    dashed said in words (the curves alternate solid / dashed)."""
    parts = [f"<span style='color:{SERIES_COLOURS[first_colour + i]}'>"
             f"{'—' if i % 2 == 0 else '- -'} {n}</span>" for i, n in enumerate(names)]
    return f"<span style='font-size:8pt'>{title} {' &nbsp;'.join(parts)}</span>"


class PlaybackPlots(QWidget):
    """Joint heights and foot contacts over the take (pyqtgraph, built on first use), with a
    cursor line that follows (and drives) the scrubber."""

    cursor_moved = Signal(float)
    """The cursor line was dragged (s from the take start)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self._lay = QVBoxLayout(self)
        self._lay.setContentsMargins(0, 0, 0, 0)
        self.height_plot = None
        self.contact_plot = None
        self.cursors: list = []
        self._guard = False
        self.setMinimumWidth(320)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)

    def build(self) -> None:
        if self.height_plot is not None:
            return
        import pyqtgraph as pg
        pg.setConfigOptions(antialias=True, background="w", foreground="k")
        self.height_plot = pg.PlotWidget(title=_legend_title(
            "height:", ["pelvis", "head", "L foot", "R foot"], 0))
        self.contact_plot = pg.PlotWidget(title=_legend_title(
            "contact:", ["L foot", "R foot"], 2))
        self.height_plot.setLabel("left", "above the lowest point", units="m")
        self.contact_plot.setLabel("left", "contact")
        self.contact_plot.setYRange(-0.05, 1.05)
        self.contact_plot.setXLink(self.height_plot)
        for plot in (self.height_plot, self.contact_plot):
            plot.setLabel("bottom", "from the take start", units="s")
            plot.showGrid(x=True, y=True, alpha=0.25)
            plot.setMenuEnabled(False)
            line = pg.InfiniteLine(0.0, angle=90, movable=True,
                                   pen=pg.mkPen(OKABE_ITO["vermillion"], width=2))
            line.sigPositionChanged.connect(self._line_moved)
            plot.addItem(line)
            self.cursors.append(line)
        self._lay.addWidget(self.height_plot, 3)
        self._lay.addWidget(self.contact_plot, 2)

    def show_track(self, track: PoseTrack | None, t0_ns: int) -> None:
        self.build()
        for plot in (self.height_plot, self.contact_plot):
            for item in list(plot.listDataItems()):
                plot.removeItem(item)
        if track is None or track.num_frames == 0:
            return
        import pyqtgraph as pg
        t = (track.t_ns - int(t0_ns)) / 1e9
        floor = float(np.nanmin(track.joints_world[:, :, 2]))
        for i, name in enumerate(PLOT_JOINTS):
            idx = JOINT_NAMES.index(name)
            y = track.joints_world[:, idx, 2].astype(np.float64) - floor
            y = np.where(track.valid, y, np.nan)
            style = (Qt.PenStyle.SolidLine, Qt.PenStyle.DashLine)[i % 2]
            self.height_plot.plot(t, y, pen=pg.mkPen(SERIES_COLOURS[i], width=2, style=style),
                                  name=name.replace("_", " "), connect="finite")
        if track.contacts is not None:
            for i, (name, col) in enumerate(FOOT_CONTACT_INDEX.items()):
                style = (Qt.PenStyle.SolidLine, Qt.PenStyle.DashLine)[i % 2]
                self.contact_plot.plot(t, track.contacts[:, col].astype(np.float64),
                                       pen=pg.mkPen(SERIES_COLOURS[i + 2], width=2,
                                                    style=style), name=name)

    def set_cursor(self, t_s: float) -> None:
        self._guard = True
        try:
            for line in self.cursors:
                line.setValue(t_s)
        finally:
            self._guard = False

    def cursor_value(self) -> float | None:
        return float(self.cursors[0].value()) if self.cursors else None

    def _line_moved(self, line) -> None:
        if self._guard:
            return
        v = float(line.value())
        self.set_cursor(v)
        self.cursor_moved.emit(v)


class PlaybackView(QWidget):
    """The playback tab (module docstring)."""

    message = Signal(str)
    rerun_written = Signal(str)
    """The .rrd a write_rerun job wrote (or the viewer message)."""

    def __init__(self, watcher, settings=None, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("playback")
        self.watcher = watcher
        self.settings = settings
        self.rerun_spawn = True
        """Open the rerun viewer (False: only write the .rrd, for tests/headless)."""
        self.entry: dict | None = None
        self.info: dict | None = None
        self.track: PoseTrack | None = None
        self.t_ns = 0

        self.title = QLabel("no session: choose one under Sessions and press Play")
        self.title.setObjectName("playback_title")
        f = self.title.font()
        f.setBold(True)
        self.title.setFont(f)
        self.title.setMinimumWidth(120)
        self.title.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.method = QComboBox()
        self.method.setObjectName("playback_method")
        self.method.setToolTip("which processed motion to show")
        self.method.currentTextChanged.connect(self._method_changed)
        self.play_button = QPushButton("\u25b6 Play (K)")
        self.play_button.setObjectName("play")
        self.play_button.clicked.connect(self.toggle_play)
        self.time_label = QLabel("\u2013")
        self.time_label.setObjectName("playback_time")
        self.time_label.setMinimumWidth(130)
        self.gl_check = QCheckBox("3D (OpenGL)")
        self.gl_check.setObjectName("gl_view")
        ok, why = gl_available()
        self.gl_check.setEnabled(ok)
        self.gl_check.setToolTip("an OpenGL 3D view" if ok else f"unavailable: {why}")
        self.gl_check.toggled.connect(self.set_gl)
        self.rerun_button = QPushButton("Open in Rerun")
        self.rerun_button.setObjectName("open_rerun")
        self.rerun_button.setToolTip("write the session's rerun recording (an engine job) and "
                                     "open the rerun viewer on it")
        self.rerun_button.clicked.connect(self.open_rerun)
        top = QHBoxLayout()
        top.addWidget(self.title, 1)
        top.addWidget(QLabel("Motion"))
        top.addWidget(self.method)
        top.addWidget(self.play_button)
        top.addWidget(self.time_label)
        top.addWidget(self.gl_check)
        top.addWidget(self.rerun_button)

        self.skeleton = SkeletonView()
        self.gl_view: GLSkeletonView | None = None
        self.plots = PlaybackPlots()
        self.plots.cursor_moved.connect(lambda s: self.set_time(self.t0_ns + int(s * 1e9)))
        self._left = QWidget()
        ll = QVBoxLayout(self._left)
        ll.setContentsMargins(0, 0, 0, 0)
        ll.addWidget(self.skeleton)
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(self._left)
        split.addWidget(self.plots)
        split.setStretchFactor(0, 2)
        split.setStretchFactor(1, 3)
        split.setChildrenCollapsible(False)
        self._split = split
        self._sized = False
        self.timeline = Timeline()
        self.timeline.position_changed.connect(self.set_time)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(6, 6, 6, 6)
        lay.addLayout(top)
        lay.addWidget(split, 1)
        lay.addWidget(self.timeline)

        self._timer = QTimer(self)
        self._timer.setInterval(PLAY_TICK_MS)
        self._timer.timeout.connect(self._tick)
        self._play_mono: float | None = None
        self._play_from_ns = 0
        self._make_shortcuts()

    def showEvent(self, event) -> None:  # noqa: N802 - Qt API
        super().showEvent(event)
        if not self._sized and self.width() > 200:
            self._sized = True
            w = self._split.width()
            self._split.setSizes([int(w * 0.5), w - int(w * 0.5)])

    # -- keys ---------------------------------------------------------------------------------
    def _make_shortcuts(self) -> None:
        def add(key, slot) -> None:
            a = QAction(self)
            a.setShortcut(QKeySequence(key))
            a.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            a.triggered.connect(slot)
            self.addAction(a)

        add("K", self.toggle_play)
        add("Right", lambda: self.step_frames(1))
        add("Left", lambda: self.step_frames(-1))
        add("Shift+Right", lambda: self.set_time(self.t_ns + 1_000_000_000))
        add("Shift+Left", lambda: self.set_time(self.t_ns - 1_000_000_000))
        add("Home", lambda: self.set_time(self.t0_ns))
        add("End", lambda: self.set_time(self.t1_ns))
        add("]", lambda: self.jump_marker(1))
        add("[", lambda: self.jump_marker(-1))

    # -- loading ------------------------------------------------------------------------------
    @property
    def session(self) -> str | None:
        return None if self.entry is None else str(self.entry.get("path"))

    @property
    def t0_ns(self) -> int:
        return self.timeline.t0_ns

    @property
    def t1_ns(self) -> int:
        return self.timeline.t1_ns

    def load(self, entry: dict, info: dict | None = None) -> None:
        """Show a session: its `list_sessions` entry and (for markers/gaps) `session_info`."""
        self.stop()
        self.entry, self.info = dict(entry), info
        path = str(entry.get("path"))
        self.title.setText(f"{Path(path).name}")
        self.title.setToolTip(path)
        methods = list(entry.get("pose_methods") or [])
        preferred = str(self.settings.value("playback/method", "") or "") \
            if self.settings is not None else ""
        self.method.blockSignals(True)
        self.method.clear()
        self.method.addItems(methods)
        if preferred in methods:
            self.method.setCurrentText(preferred)
        self.method.blockSignals(False)
        self.method.setEnabled(bool(methods))
        self._load_track(self.method.currentText() if methods else None)
        self.set_info(info)
        self.set_time(self.t0_ns)

    def set_info(self, info: dict | None) -> None:
        """Markers and gaps from `session_info` (may arrive after `load`)."""
        self.info = info
        e = self.entry or {}
        t0 = e.get("started_utc_ns")
        t1 = e.get("stopped_utc_ns")
        tr = self.track
        if t0 is None:
            t0 = int(tr.t_ns[0]) if tr is not None and tr.num_frames else 0
        if t1 is None:
            dur = (info or {}).get("duration_s")
            t1 = (int(t0 + dur * 1e9) if dur else
                  (int(tr.t_ns[-1]) if tr is not None and tr.num_frames else t0 + 1))
        self.timeline.set_take(int(t0), int(t1))
        gaps = []
        for seg, t in ((info or {}).get("trackers") or {}).items():
            for g in t.get("gaps") or []:
                if isinstance(g, (list, tuple)) and len(g) >= 2:
                    gaps.append((int(g[0]), int(g[1]), seg))
        markers = [(int(m["t_utc_ns"]), str(m.get("label", "")))
                   for m in (info or {}).get("markers") or []]
        processed = ((int(tr.t_ns[0]), int(tr.t_ns[-1])) if tr is not None and tr.num_frames
                     else None)
        self.timeline.set_annotations(markers=markers, gaps=gaps,
                                      calibrations=e.get("calibrations") or [],
                                      processed=processed,
                                      processed_label=f"processed: {tr.method}"
                                      if tr is not None else "")
        self.plots.show_track(self.track, self.t0_ns)
        self.set_time(self.t_ns)

    def _load_track(self, method: str | None) -> None:
        self.track = None
        note = ""
        if method and self.session:
            try:
                self.track = load_pose_track(self.session, method)
            except (OSError, ValueError) as e:
                note = f"cannot read the {method} result: {e}"
                self.message.emit(note)
        self.skeleton.set_track(self.track, note)
        if self.gl_view is not None:
            self.gl_view.set_track(self.track)

    def _method_changed(self, method: str) -> None:
        if not method or self.entry is None:
            return
        if self.settings is not None:
            self.settings.setValue("playback/method", method)
        self._load_track(method)
        self.set_info(self.info)

    # -- time ---------------------------------------------------------------------------------
    def set_time(self, t_ns: int) -> None:
        """Move everything to `t_ns` (UTC ns; clamped to the take)."""
        t = min(max(int(t_ns), self.t0_ns), self.t1_ns)
        self.t_ns = t
        self.timeline.set_position(t)
        k = self.track.frame_at(t) if self.track is not None else 0
        self.skeleton.set_frame(k)
        if self.gl_view is not None:
            self.gl_view.set_frame(k)
        self.plots.set_cursor((t - self.t0_ns) / 1e9)
        self.time_label.setText(f"{(t - self.t0_ns) / 1e9:6.2f} / "
                                f"{(self.t1_ns - self.t0_ns) / 1e9:.2f} s")

    @property
    def frame(self) -> int:
        return self.skeleton.frame

    def step_frames(self, n: int) -> None:
        tr = self.track
        if tr is None or tr.num_frames == 0:
            self.set_time(self.t_ns + int(n * 1e9 / 30))
            return
        k = min(max(tr.frame_at(self.t_ns) + n, 0), tr.num_frames - 1)
        self.set_time(int(tr.t_ns[k]))

    def jump_marker(self, direction: int) -> None:
        ts = sorted(t for t, _ in self.timeline.markers)
        if direction > 0:
            nxt = [t for t in ts if t > self.t_ns]
        else:
            nxt = [t for t in ts if t < self.t_ns][::-1]
        if nxt:
            self.set_time(nxt[0])

    def toggle_play(self) -> None:
        if self._timer.isActive():
            self.stop()
        else:
            if self.t_ns >= self.t1_ns:
                self.set_time(self.t0_ns)
            self._play_mono = time.monotonic()
            self._play_from_ns = self.t_ns
            self._timer.start()
            self.play_button.setText("\u23f8 Pause (K)")

    def stop(self) -> None:
        self._timer.stop()
        self.play_button.setText("\u25b6 Play (K)")

    @property
    def playing(self) -> bool:
        return self._timer.isActive()

    def _tick(self) -> None:
        if self._play_mono is None:
            return
        t = self._play_from_ns + int((time.monotonic() - self._play_mono) * 1e9)
        self.set_time(t)
        if t >= self.t1_ns:
            self.stop()

    # -- GL -----------------------------------------------------------------------------------
    def set_gl(self, on: bool) -> None:
        """Swap the QPainter skeleton for the OpenGL view (only where `gl_available`)."""
        if on and self.gl_view is None:
            ok, why = gl_available()
            if not ok:
                self.gl_check.setChecked(False)
                self.message.emit(f"3D view unavailable: {why}")
                return
            self.gl_view = GLSkeletonView()
            self._left.layout().addWidget(self.gl_view)
            self.gl_view.set_track(self.track)
            self.gl_view.set_frame(self.frame)
        if self.gl_view is not None:
            self.gl_view.setVisible(on)
        self.skeleton.setVisible(not on)

    # -- rerun --------------------------------------------------------------------------------
    def open_rerun(self) -> None:
        if not self.session:
            self.message.emit("choose a session first")
            return
        cmd = msg.WriteRerun(session=self.session, spawn=self.rerun_spawn)
        self.rerun_button.setEnabled(False)
        self.message.emit("writing the rerun recording\u2026")

        def done(ev: msg.JobEvent) -> None:
            self.rerun_button.setEnabled(True)
            res = ev.result or {}
            where = str(res.get("path") or res.get("message") or "")
            self.message.emit(f"rerun: {where}" + (" (viewer opened)" if self.rerun_spawn
                                                   else ""))
            self.rerun_written.emit(where)

        def failed(err: str) -> None:
            self.rerun_button.setEnabled(True)
            self.message.emit(f"rerun failed: {err}")

        self.watcher.submit(cmd, on_done=done, on_failed=failed)
