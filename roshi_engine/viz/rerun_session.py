"""A session as a Rerun recording (`.rrd`), and the viewer process that opens it.

This is the only module that logs to Rerun: `write_session_rrd` reads a session folder
(`open_session`) and writes one `.rrd` file holding

- per tracker, `world/trackers/<segment>/R_Wi_S`: Transform3D rotations (one row per sample,
  sent as columns) on the timelines `utc` (timestamps from `t_utc_ns`, `t_arrival_ns` where that
  is -1) and `sample` (the sample's index within its tracker), under a static layout offset
  `world/trackers/<segment>` (trackers sit on a grid so their axes do not overlap; each
  tracker's world frame W_i is its own, so the offset carries no meaning beyond layout), with
  static axes drawn at the sensor frame;
- scalar plots `plots/<segment>/gyro/{x,y,z}` (rad/s), `plots/<segment>/accel/{x,y,z}` (m/s²,
  where recorded), `plots/<segment>/battery_pct` (%, samples and status reports) and
  `plots/<segment>/rate_hz` (rate over the last `RATE_WINDOW` sample intervals);
- `events/markers`, `events/gaps` (logged gap events and gaps found in the sample times, the
  `roshi info` rule) and `events/log` (every other event) as text-log rows on `utc`;
- the head trajectory, if `imports/aria/head_trajectory.arrow` or
  `imports/roshi_reference/head_trajectory.arrow` or `imports/tum/head_trajectory.arrow` exists, as `world/glasses/cpf` transforms (T_world_cpf,
  valid rows only) plus a static line strip `world/glasses/path`;
- body motion of every processing result (`pose/<method>/pose.npz`) as
  `world/body/<method>/bones` line strips (21 parent→child segments per frame) and
  `world/body/<method>/joints` points (22 per frame), valid frames only, on `utc`, plus the
  pelvis transform `world/body/<method>/pelvis` (the SMPL root pose, wxyz → xyzw); the body
  lives in the SLAM world like the glasses, so both line up in the 3D view;
- egocentric video where a session carries one (`imports/<kind>/video.mp4` with
  `rgb_frames.arrow` or `frames.arrow` giving `t_utc_ns` per `frame_index`) as an AssetVideo
  at `world/glasses/rgb` and frame references on `utc`;
- static `info/manifest` and `info/hardware_profile` text documents;
- a blueprint built in code (`session_blueprint`): a 3D view of `world/`, time-series views of
  `plots/` (one tab per segment), a text-log view of `events/`, the info documents.

Quaternions are wxyz everywhere in roshi; Rerun wants xyzw, converted here with
`quat_wxyz_to_xyzw`. Each call builds its own `rr.RecordingStream` (no global recording).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb

from roshi_engine.aria.head import read_head_trajectory
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.geometry.so3 import quat_wxyz_to_xyzw
from roshi_engine.session.info import find_gaps
from roshi_engine.session.reader import Session, open_session

APPLICATION_ID = "roshi"
"""Rerun application id of every roshi recording."""
DEFAULT_RELPATH = Path("viz") / "session.rrd"
"""Where `write_session_rrd` writes by default, relative to the session folder."""
HEAD_IMPORTS = ("aria", "roshi_reference", "tum")
"""`imports/<kind>/head_trajectory.arrow` looked for, in this order (first found is used)."""
VIDEO_IMPORTS = ("aria", "roshi_reference", "tum")
"""`imports/<kind>/video.mp4` looked for, in this order."""
RATE_WINDOW = 10
"""Sample intervals the plotted per-tracker rate is averaged over."""
LAYOUT_SPACING_M = 0.5
"""Grid spacing (m) of the per-tracker layout offsets in the 3D view."""
TRACKER_AXIS_LENGTH_M = 0.15
"""Length (m) of the axes drawn at each tracker's sensor frame."""


def _utc_index(t_ns: np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn("utc", timestamp=np.asarray(t_ns, np.int64).astype("datetime64[ns]"))


def _sample_times(t_utc_ns: np.ndarray, t_arrival_ns: np.ndarray) -> np.ndarray:
    """(N,) int64 ns: t_utc_ns, else t_arrival_ns where it is -1 (-1 where neither is set)."""
    return np.where(t_utc_ns >= 0, t_utc_ns, t_arrival_ns)


def rolling_rate_hz(t_ns: np.ndarray, window: int = RATE_WINDOW) -> np.ndarray:
    """(N,) float64 Hz: k / (t[i] - t[i-k]) with k = min(i, window), for sorted times `t_ns`
    (N,) int64 ns; NaN for the first sample and where the span is not positive."""
    t = np.asarray(t_ns, np.int64)
    n = t.shape[0]
    out = np.full(n, np.nan)
    if n < 2:
        return out
    i = np.arange(n)
    k = np.minimum(i, window)
    span = (t - t[i - k]).astype(np.float64)
    ok = (k > 0) & (span > 0)
    out[ok] = k[ok] * 1e9 / span[ok]
    return out


def _send_scalars(rec: rr.RecordingStream, path: str, t_ns: np.ndarray, values: np.ndarray,
                  sample: np.ndarray | None = None) -> None:
    """One scalar series (finite values only) as a column on utc (and sample, if given)."""
    v = np.asarray(values, np.float64)
    ok = np.isfinite(v)
    if not ok.any():
        return
    indexes = [_utc_index(t_ns[ok])]
    if sample is not None:
        indexes.append(rr.TimeColumn("sample", sequence=np.asarray(sample)[ok]))
    rec.send_columns(path, indexes=indexes, columns=rr.Scalars.columns(scalars=v[ok]))


def _send_text_rows(rec: rr.RecordingStream, path: str, rows: list[tuple[int, str, str]]) -> None:
    """Text-log rows `(t_ns, level, text)` as one column on utc."""
    if not rows:
        return
    rows = sorted(rows, key=lambda r: r[0])
    rec.send_columns(path, indexes=[_utc_index(np.array([r[0] for r in rows], np.int64))],
                     columns=rr.TextLog.columns(text=[r[2] for r in rows],
                                                level=[r[1] for r in rows]))


def _layout_offset(index: int, count: int) -> list[float]:
    cols = max(1, int(np.ceil(np.sqrt(count))))
    return [float(index % cols) * LAYOUT_SPACING_M, float(index // cols) * LAYOUT_SPACING_M, 0.0]


def _log_trackers(rec: rr.RecordingStream, session: Session) -> list[str]:
    """Per-tracker transforms and plots; returns the segments logged, in tracker-id order."""
    table = session.samples_table()
    batch = session.samples()
    segcol = np.asarray(table.column("segment").to_numpy(zero_copy_only=False), dtype=object)
    times = _sample_times(batch.t_utc_ns, batch.t_arrival_ns)
    trackers = dict(session.trackers)
    for tid in np.unique(batch.tracker_id):
        tid = int(tid)
        if tid not in trackers:
            seg = segcol[batch.tracker_id == tid]
            trackers[tid] = str(seg[0]) if seg.size and seg[0] else session.profile.segment(tid)
    status = session.status()
    rate_nom = float(session.profile.rate_hz)
    segments: list[str] = []
    order = sorted(trackers)
    for pos, tid in enumerate(order):
        seg = trackers[tid]
        segments.append(seg)
        base = f"world/trackers/{seg}"
        rec.log(base, rr.Transform3D(translation=_layout_offset(pos, len(order))), static=True)
        rec.log(f"{base}/R_Wi_S", rr.TransformAxes3D(axis_length=TRACKER_AXIS_LENGTH_M),
                static=True)
        sel = np.nonzero((batch.tracker_id == tid) & (times >= 0))[0]
        plots = f"plots/{seg}"
        if sel.size:
            t = times[sel]
            sample_idx = np.arange(sel.size, dtype=np.int64)
            q_xyzw = quat_wxyz_to_xyzw(batch.quat_wxyz[sel]).astype(np.float32)
            rec.send_columns(f"{base}/R_Wi_S",
                             indexes=[_utc_index(t), rr.TimeColumn("sample", sequence=sample_idx)],
                             columns=rr.Transform3D.columns(quaternion=q_xyzw))
            for k, axis in enumerate("xyz"):
                _send_scalars(rec, f"{plots}/gyro/{axis}", t, batch.gyro_rps[sel, k], sample_idx)
                _send_scalars(rec, f"{plots}/accel/{axis}", t, batch.accel_mps2[sel, k],
                              sample_idx)
            order_t = np.argsort(t, kind="stable")
            _send_scalars(rec, f"{plots}/rate_hz", t[order_t], rolling_rate_hz(t[order_t]))
        # battery: from the samples (RoSHI ASCII) and from status reports (binary protocol)
        bt = [times[sel]] if sel.size else []
        bv = [batch.battery_pct[sel]] if sel.size else []
        smask = (status.tracker_id == tid) & (status.t_arrival_ns >= 0)
        bt.append(status.t_arrival_ns[smask])
        bv.append(status.battery_pct[smask])
        _send_scalars(rec, f"{plots}/battery_pct", np.concatenate(bt), np.concatenate(bv))
        gaps = find_gaps(times[sel], rate_nom) if sel.size else []
        _send_text_rows(rec, "events/gaps/detected",
                        [(a, "WARN", f"{seg} (tracker {tid}): no samples for "
                                     f"{(b - a) / 1e9:.3f} s") for a, b in gaps])
    return segments


def _event_text(ev: dict[str, Any]) -> str:
    extra = {k: v for k, v in ev.items() if k not in ("t_utc_ns", "kind")}
    return f"{ev['kind']}: {json.dumps(extra, separators=(', ', ': '), ensure_ascii=False)}"


def _log_events(rec: rr.RecordingStream, session: Session) -> None:
    markers: list[tuple[int, str, str]] = []
    gaps: list[tuple[int, str, str]] = []
    other: list[tuple[int, str, str]] = []
    for ev in session.events():
        kind, t = ev["kind"], int(ev["t_utc_ns"])
        if kind == "marker":
            markers.append((t, "INFO", f"marker: {ev.get('label', '')} "
                                       f"({ev.get('source', 'live')})"))
        elif kind == "gap":
            start = ev.get("start_ns")
            t0 = int(start) if isinstance(start, int) and not isinstance(start, bool) else t
            gaps.append((t0, "WARN", _event_text(ev)))
        else:
            level = {"error": "ERROR", "disk_full": "ERROR", "disconnected": "WARN",
                     "recovered": "WARN"}.get(kind, "INFO")
            other.append((t, level, _event_text(ev)))
    _send_text_rows(rec, "events/markers", markers)
    _send_text_rows(rec, "events/gaps/logged", gaps)
    _send_text_rows(rec, "events/log", other)


def find_head_trajectory(session_dir: Path) -> Path | None:
    """The session's `imports/<kind>/head_trajectory.arrow` (kinds `HEAD_IMPORTS`), or None."""
    for kind in HEAD_IMPORTS:
        p = session_dir / "imports" / kind / "head_trajectory.arrow"
        if p.is_file():
            return p
    return None


def _log_head(rec: rr.RecordingStream, path: Path) -> None:
    head = read_head_trajectory(path)
    T = head.Ts_world_cpf
    ok = head.valid & np.all(np.isfinite(T), axis=1) & (head.t_utc_ns >= 0)
    if not ok.any():
        return
    q_xyzw = quat_wxyz_to_xyzw(T[ok, :4]).astype(np.float32)
    rec.send_columns("world/glasses/cpf", indexes=[_utc_index(head.t_utc_ns[ok])],
                     columns=rr.Transform3D.columns(translation=T[ok, 4:].astype(np.float32),
                                                    quaternion=q_xyzw))
    rec.log("world/glasses/cpf", rr.TransformAxes3D(axis_length=0.1), static=True)
    rec.log("world/glasses/path", rr.LineStrips3D([T[ok, 4:]]), static=True)


def _log_bodies(rec: rr.RecordingStream, session_dir: Path) -> list[str]:
    """Every pose result of the session (module docstring); returns the methods logged."""
    from roshi_engine.body.topology import PARENTS
    from roshi_engine.pose.result import list_pose_results, read_pose_npz
    done = []
    for entry in list_pose_results(session_dir):
        try:
            res = read_pose_npz(entry["path"])
        except RoshiError:
            continue  # a broken result is not a reason to fail the whole recording
        ok = res.valid & np.all(np.isfinite(res.joints_world), axis=(1, 2))
        if not ok.any():
            continue
        J = res.joints_world[ok]
        n = J.shape[0]
        child = np.arange(1, 22)
        par = np.array(PARENTS[1:])
        segs = np.stack([J[:, par], J[:, child]], axis=2).reshape(n * 21, 2, 3)
        base = f"world/body/{res.method}"
        idx = [_utc_index(res.t_ns[ok])]
        rec.send_columns(f"{base}/bones", indexes=idx,
                         columns=rr.LineStrips3D.columns(strips=list(segs)).partition([21] * n))
        rec.send_columns(f"{base}/joints", indexes=idx,
                         columns=rr.Points3D.columns(positions=J.reshape(-1, 3)).partition([22] * n))
        T = res.T_world_root[ok]
        rec.send_columns(f"{base}/pelvis", indexes=idx,
                         columns=rr.Transform3D.columns(
                             translation=T[:, 4:].astype(np.float32),
                             quaternion=quat_wxyz_to_xyzw(T[:, :4]).astype(np.float32)))
        rec.log(f"{base}/pelvis", rr.TransformAxes3D(axis_length=0.15), static=True)
        done.append(res.method)
    return done


def _frame_times(folder: Path) -> tuple[Path, np.ndarray, np.ndarray] | None:
    for name in ("rgb_frames.arrow", "frames.arrow"):
        p = folder / name
        if not p.is_file():
            continue
        try:
            with pa.memory_map(str(p)) as src:
                table = pa.ipc.open_file(src).read_all()
        except pa.ArrowInvalid as e:
            raise InputFileError(f"is not an Arrow IPC file ({e})", path=p) from None
        for col in ("frame_index", "t_utc_ns"):
            if col not in table.column_names:
                raise InputFileError("missing column", path=p, field=col)
        return (p, np.asarray(table.column("frame_index").to_numpy(), np.int64),
                np.asarray(table.column("t_utc_ns").to_numpy(), np.int64))
    return None


def _log_video(rec: rr.RecordingStream, session_dir: Path) -> None:
    """Egocentric video, where an import folder holds `video.mp4` and its frame times."""
    for kind in VIDEO_IMPORTS:
        folder = session_dir / "imports" / kind
        video = folder / "video.mp4"
        frames = _frame_times(folder) if video.is_file() else None
        if frames is None:
            continue
        _, frame_index, t_utc = frames
        asset = rr.AssetVideo(path=video)
        try:
            pts_ns = np.asarray(asset.read_frame_timestamps_nanos(), np.int64)
        except Exception as e:  # rerun raises a plain RuntimeError on undecodable files
            raise InputFileError(f"cannot be read as H.264/H.265/AV1 MP4 ({e})",
                                 path=video) from None
        ok = (frame_index >= 0) & (frame_index < pts_ns.shape[0]) & (t_utc >= 0)
        rec.log("world/glasses/rgb", asset, static=True)
        if ok.any():
            rec.send_columns("world/glasses/rgb", indexes=[_utc_index(t_utc[ok])],
                             columns=rr.VideoFrameReference.columns_nanos(
                                 pts_ns[frame_index[ok]]))
        return


def _manifest_summary(session: Session) -> str:
    m = session.manifest
    lines = [f"# Session {m['id']}", "", f"- path: `{session.path}`", f"- state: {m['state']}",
             f"- created: {m.get('created_utc', '')}",
             f"- protocol: {m.get('link', {}).get('protocol', '')}",
             f"- port: `{m.get('link', {}).get('port', '')}`",
             f"- subject: {json.dumps(m.get('subject'), ensure_ascii=False)}",
             f"- notes: {m.get('notes', '')}", "", "| tracker | segment |", "|---|---|"]
    lines += [f"| {tid} | {seg} |" for tid, seg in sorted(session.trackers.items())]
    return "\n".join(lines) + "\n"


def _profile_text(session: Session) -> str:
    p = session.profile
    return (f"# Hardware profile {p.name}\n\n- imu: {p.imu_model}\n- protocol: {p.protocol}\n"
            f"- rate: {p.rate_hz:g} Hz\n- tags: {p.tag_family}, {p.tag_size_m * 1000:g} mm\n"
            f"- source: {p.source}\n\n```json\n"
            f"{json.dumps(p.to_dict(), indent=2, ensure_ascii=False)}\n```\n")


def session_blueprint(segments: list[str]) -> rrb.Blueprint:
    """The layout sent with every session: 3D view of world/, per-segment plots, events."""
    plots: list[Any] = [rrb.TimeSeriesView(origin=f"plots/{seg}", name=seg) for seg in segments]
    if not plots:
        plots = [rrb.TimeSeriesView(origin="plots", name="plots")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(rrb.Spatial3DView(origin="world", name="world"),
                         rrb.TextLogView(origin="events", name="events"), row_shares=[3, 1]),
            rrb.Vertical(rrb.Tabs(*plots, name="plots"),
                         rrb.Tabs(rrb.TextDocumentView(origin="info/manifest", name="manifest"),
                                  rrb.TextDocumentView(origin="info/hardware_profile",
                                                       name="hardware profile")),
                         row_shares=[3, 1]),
            column_shares=[1, 1]),
        rrb.TimePanel(timeline="utc"),
        collapse_panels=False,
    )


def write_session_rrd(session_dir: str | Path, out_path: str | Path | None = None) -> Path:
    """Write the session at `session_dir` as a Rerun recording; return the `.rrd` path.

    `out_path` defaults to `<session>/viz/session.rrd` (the folder is created). The
    recording's id is the session's id (manifest `id`), application id "roshi". A crashed take
    is recovered on opening (`open_session`). Contents: module docstring."""
    session = open_session(session_dir)
    out = Path(out_path) if out_path is not None else session.path / DEFAULT_RELPATH
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise RoshiError(f"cannot create the folder ({e.strerror})", path=out.parent) from None
    if out.is_dir():
        raise RoshiError("is a folder; give a .rrd file path", path=out)
    tmp = out.with_name(out.name + ".partial")
    rec = rr.RecordingStream(application_id=APPLICATION_ID,
                             recording_id=str(session.manifest["id"]))
    try:
        rec.save(tmp)
        rec.send_recording_name(f"roshi {session.path.name}")
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("info/manifest", rr.TextDocument(_manifest_summary(session),
                                                 media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log("info/hardware_profile", rr.TextDocument(_profile_text(session),
                                                         media_type=rr.MediaType.MARKDOWN),
                static=True)
        segments = _log_trackers(rec, session)
        _log_events(rec, session)
        head = find_head_trajectory(session.path)
        if head is not None:
            _log_head(rec, head)
        _log_bodies(rec, session.path)
        _log_video(rec, session.path)
        rec.send_blueprint(session_blueprint(segments))
        rec.flush()
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)  # never leave a half-written recording behind
        raise
    rec.disconnect()
    os.replace(tmp, out)
    return out


def find_viewer() -> Path | None:
    """The `rerun` viewer executable next to the running Python (a venv's bin/), else on PATH."""
    here = Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")
    if here.is_file() and os.access(here, os.X_OK):
        return here
    found = shutil.which("rerun")
    return Path(found) if found else None


def _has_display() -> bool:
    if sys.platform.startswith("linux") or "bsd" in sys.platform:
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True  # macOS / Windows always have a window server for a desktop session


def spawn_viewer(rrd_path: str | Path) -> subprocess.Popen[bytes]:
    """Start the Rerun viewer on `rrd_path` (detached; output discarded) and return it.

    RoshiError when the file is missing, no `rerun` executable is found (`find_viewer`), or
    there is no display to open a window on."""
    path = Path(rrd_path)
    if not path.is_file():
        raise RoshiError("no such file", path=path)
    exe = find_viewer()
    if exe is None:
        raise RoshiError("no 'rerun' viewer executable next to the Python interpreter or on "
                         "PATH", path=path, hint="install rerun-sdk, or open the file on "
                         "another machine with `rerun FILE`")
    if not _has_display():
        raise RoshiError("no display (DISPLAY / WAYLAND_DISPLAY unset) to open the viewer on",
                         path=path, hint="copy the file to a desktop and run `rerun FILE`")
    try:
        return subprocess.Popen([str(exe), str(path)], stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
    except OSError as e:
        raise RoshiError(f"cannot start the viewer {exe} ({e.strerror})", path=path) from None


def view_session(session: str | Path, rrd: str | Path | None = None,
                 viewer: bool = True) -> Path:
    """`roshi view`: write the session's .rrd (`write_session_rrd`), then open it in the
    viewer unless `viewer` is False; returns the .rrd path."""
    out = write_session_rrd(session, rrd)
    if viewer:
        spawn_viewer(out)
    return out
