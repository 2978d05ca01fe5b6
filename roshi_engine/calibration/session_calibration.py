"""`roshi calibrate SESSION`: calibrate a session's trackers and store the result as a version.

Methods (`method`):

- "vision" (default when the session holds an imported RoSHI calibration recording:
  `imports/roshi_reference/detections.arrow` and `body_estimator.npz`): every tag detection of
  tag k is tracker k + 1's; its phone time is put on the PC clock with the applied phone↔PC
  offset (`sync.report.applied_offsets(manifest)["phone_to_pc_ns"]`, 0 when none was applied)
  and matched to the tracker's nearest IMU sample (`sync.align.nearest_indices`, at most
  `MAX_IMU_GAP_NS` away, else no IMU value for that frame); the body estimator's global bone
  rotation R_C_B of the same video frame (by frame index) for the tracker's segment
  (`body.topology.SEGMENT_TO_JOINT`) completes the frame → `solve.solve_vision_calibration`.
- "pose": the session's samples are put on a common 100 Hz grid (nearest sample within
  `MAX_IMU_GAP_NS`), the earliest still window (`pose_method.find_still_windows`) at/after
  `from_t` is taken as an N-pose, and `solve_pose_calibration(worlds="common_heading")` solves
  it. The body's facing in the pelvis IMU world (one global yaw, a gauge choice for common
  heading worlds) comes from the newest stored version's pelvis R_B_S when there is one, else
  heading 0.
- "motion": the pose result as the prior, then `solve_motion_calibration` with the whole take
  (at/after `from_t`) as the moving window and the still window as the standing one (needs
  gyro samples).

Without a method: "vision" when the data allows it; otherwise a one-line `RoshiError` saying
which method the data allows and the exact command to run (or what to record).

`from_t` ("12.5": seconds from the take start, or an ISO-8601 UTC time, like `roshi marker`)
restricts the data to at/after that time and is the new version's `applies_from_utc_ns`
(default: the session start). The result is stored with `calibration.store.add_version`;
`export_json` also writes the reference-layout `imu_calibration.json`
(`CalibrationResult.to_reference_json()`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyarrow as pa

from roshi_engine.body.topology import SEGMENT_TO_JOINT
from roshi_engine.calibration.motion_method import solve_motion_calibration
from roshi_engine.calibration.pose_method import (ImuTake, StillnessConfig, TrackerStream,
                                                  find_still_windows, solve_pose_calibration)
from roshi_engine.calibration.solve import (CalibrationObservations, CalibrationResult,
                                            TrackerObservations, solve_vision_calibration)
from roshi_engine.calibration.store import add_version, list_versions, load_version, version_path
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.geometry.so3 import quat_to_matrix
from roshi_engine.link.profile import HardwareProfile
from roshi_engine.session.manifest import atomic_write_bytes, utc_iso
from roshi_engine.session.markers import resolve_at
from roshi_engine.session.reader import Session, open_session
from roshi_engine.sync.align import nearest_indices, split_by_tracker
from roshi_engine.sync.report import applied_offsets

__all__ = [
    "Method",
    "MAX_IMU_GAP_NS",
    "DETECTIONS_RELPATH",
    "BODY_RELPATH",
    "CalibrationOutcome",
    "vision_observations",
    "imu_take",
    "available_methods",
    "calibrate_session",
]

Method = Literal["vision", "pose", "motion"]
MAX_IMU_GAP_NS = 20_000_000
"""A detection frame (or grid time) farther than this (20 ms) from a tracker's nearest IMU
sample gets no IMU value for that tracker."""
DETECTIONS_RELPATH = "imports/roshi_reference/detections.arrow"
"""Imported tag detections (phone clock) inside the session."""
BODY_RELPATH = "imports/roshi_reference/body_estimator.npz"
"""Imported body-estimator rotations (R_C_B global, 22 joints) inside the session."""
_R_COLS = [f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3)]


@dataclass(frozen=True)
class CalibrationOutcome:
    """What `calibrate_session` solved and wrote."""

    version: int
    """The new version's number N (`calibration/v<N>.json`)."""
    method: str
    """"vision", "pose" or "motion"."""
    result: CalibrationResult
    """Per-tracker calibration and quality."""
    path: Path
    """The version file written."""
    applies_from_utc_ns: int
    """UTC ns from which the version holds."""
    source: dict[str, Any]
    """What data it came from (as stored in the version file)."""
    export_path: Path | None = None
    """The imu_calibration.json written with `export_json`, else None."""
    notes: tuple[str, ...] = field(default=())
    """Assumptions the method made (e.g. the heading gauge of the pose method)."""

    @property
    def status(self) -> str:
        """Worst tracker status."""
        return self.result.status

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (no NaN: unknown values are null) for clients such as the studio:
        `version, method, status, applies_from_utc_ns, path, export_path, notes, source,
        thresholds {min_bone_samples, min_heading_samples}` and `trackers`, one dict per
        tracker in id order: `tracker_id, segment, tag_id, status, reasons` (operator
        sentences, worst first), `num_samples` (frames used for R_B_S), `num_heading_samples`,
        `inlier_ratio, dispersion_deg, heading_deg, tilt_deg, heading_dispersion_deg`."""
        def num(x: float) -> float | None:
            return float(x) if np.isfinite(x) else None

        th = self.result.thresholds
        return {
            "version": int(self.version), "method": self.method, "status": self.status,
            "applies_from_utc_ns": int(self.applies_from_utc_ns), "path": str(self.path),
            "export_path": None if self.export_path is None else str(self.export_path),
            "notes": list(self.notes),
            "source": json.loads(json.dumps(self.source, default=str)),
            "thresholds": {"min_bone_samples": int(th.min_bone_samples),
                           "min_heading_samples": int(th.min_heading_samples)},
            "trackers": [{"tracker_id": int(tc.tracker_id), "segment": tc.segment,
                          "tag_id": int(tc.tag_id), "status": tc.status,
                          "reasons": list(tc.quality.reasons),
                          "num_samples": int(tc.num_samples),
                          "num_heading_samples": int(tc.num_heading_samples),
                          "inlier_ratio": num(tc.inlier_ratio),
                          "dispersion_deg": num(tc.dispersion_deg),
                          "heading_deg": num(tc.heading_deg), "tilt_deg": num(tc.tilt_deg),
                          "heading_dispersion_deg": num(tc.heading_dispersion_deg)}
                         for tc in self.result.trackers.values()],
        }

    def lines(self) -> list[str]:
        """Lines for the CLI: a header, one row per tracker (status and reason), the files."""
        out = [f"calibration v{self.version} ({self.method}): {self.status}, applies from "
               f"{utc_iso(self.applies_from_utc_ns)}"]
        out.append(f"{'id':>3} {'segment':<15} {'status':<6} {'samples':>7} {'spread':>7} "
                   f"{'heading':>8}  reason")
        for tc in self.result.trackers.values():
            spread = f"{tc.dispersion_deg:6.1f}°" if np.isfinite(tc.dispersion_deg) else "      -"
            head = f"{tc.heading_deg:7.1f}°" if np.isfinite(tc.heading_deg) else "       -"
            out.append(f"{tc.tracker_id:>3} {tc.segment:<15} {tc.status:<6} "
                       f"{tc.num_samples:>7d} {spread} {head}  {tc.reason or 'ok'}")
        bad = [tc.segment for tc in self.result.trackers.values() if tc.status != "pass"]
        if bad:
            out.append(f"needs another look: {', '.join(bad)}")
        out += [f"note: {n}" for n in self.notes]
        out.append(f"written: {self.path}")
        if self.export_path is not None:
            out.append(f"exported: {self.export_path}")
        return out


# ---------------------------------------------------------------------------------------------
# inputs


def _read_ipc(path: Path) -> pa.Table:
    try:
        with pa.memory_map(str(path)) as src:
            return pa.ipc.open_file(src).read_all()
    except (pa.ArrowInvalid, OSError) as e:
        raise InputFileError(f"is not an Arrow IPC file ({e})", path=path) from None


def _read_detections(path: Path) -> dict[str, np.ndarray]:
    table = _read_ipc(path)
    for col in ("frame_index", "t_utc_ns", "tag_id", *_R_COLS):
        if col not in table.column_names:
            raise InputFileError("missing column", path=path, field=col)
    R = np.stack([np.asarray(table.column(c).to_numpy(), np.float64) for c in _R_COLS],
                 axis=1).reshape(-1, 3, 3)
    return {"frame_index": np.asarray(table.column("frame_index").to_numpy(), np.int64),
            "t_utc_ns": np.asarray(table.column("t_utc_ns").to_numpy(), np.int64),
            "tag_id": np.asarray(table.column("tag_id").to_numpy(), np.int64), "R_C_T": R}


def _read_body(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: np.asarray(z[k]) for k in ("frame_index", "t_utc_ns", "R_C_B")
                    if k in z.files}
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not a readable npz ({e})", path=path) from None
    for k in ("frame_index", "R_C_B"):
        if k not in data:
            raise InputFileError("missing array", path=path, field=k)
    R = data["R_C_B"]
    if R.ndim != 4 or R.shape[1] < 22 or R.shape[2:] != (3, 3) or \
            R.shape[0] != data["frame_index"].shape[0]:
        raise InputFileError(f"has shape {R.shape}, expected (N, 22, 3, 3)", path=path,
                             field="R_C_B")
    return {"frame_index": data["frame_index"].astype(np.int64),
            "R_C_B": R.astype(np.float64)}


def vision_observations(session: Session, *, from_ns: int | None = None,
                        max_gap_ns: int = MAX_IMU_GAP_NS
                        ) -> tuple[CalibrationObservations, dict[str, Any]]:
    """Time-matched observations of an imported calibration recording, and a source summary.

    Every profile tracker gets an entry (possibly empty, so the operator sees it fail). Tag id
    k ↔ tracker k + 1; detection times (phone clock) + the applied `phone_to_pc_ns` are matched
    to the tracker's nearest IMU sample within `max_gap_ns`; R_C_B by frame index. `from_ns`:
    only frames whose PC time is at/after it."""
    det = _read_detections(session.path / DETECTIONS_RELPATH)
    body = _read_body(session.path / BODY_RELPATH)
    profile = session.profile
    offset = int(applied_offsets(session.manifest).get("phone_to_pc_ns", 0))
    t_pc = det["t_utc_ns"] + offset
    keep = np.ones(t_pc.shape[0], bool) if from_ns is None else t_pc >= int(from_ns)
    body_row = {int(f): i for i, f in enumerate(body["frame_index"].tolist())}
    streams = split_by_tracker(session.samples())
    trackers: dict[int, TrackerObservations] = {}
    n_imu = n_body = 0
    for tid in sorted(int(t) for t in profile.trackers):
        seg = profile.segment(tid)
        sel = np.flatnonzero(keep & (det["tag_id"] == tid - 1))
        sel = sel[np.argsort(t_pc[sel], kind="stable")]
        t = t_pc[sel]
        R_C_T = det["R_C_T"][sel]
        R_C_B = np.full((sel.size, 3, 3), np.nan)
        joint = SEGMENT_TO_JOINT.get(seg)
        if joint is not None:
            rows = np.array([body_row.get(int(f), -1) for f in det["frame_index"][sel].tolist()],
                            np.int64)
            ok = rows >= 0
            R_C_B[ok] = body["R_C_B"][rows[ok], joint]
            n_body += int(ok.sum())
        R_Wi_S = np.full((sel.size, 3, 3), np.nan)
        if tid in streams and sel.size:
            t_imu, q_imu, _ = streams[tid]
            idx, valid, _ = nearest_indices(t, t_imu, max_gap_ns)
            R_Wi_S[valid] = quat_to_matrix(q_imu[idx[valid]])
            n_imu += int(valid.sum())
        trackers[tid] = TrackerObservations(t_ns=t, R_C_T=R_C_T, R_C_B=R_C_B, R_Wi_S=R_Wi_S,
                                            tag_id=tid - 1)
    used = t_pc[keep]
    source = {
        "data": "imported RoSHI calibration recording",
        "detections": DETECTIONS_RELPATH, "body_estimator": BODY_RELPATH,
        "detections_count": int(keep.sum()),
        "detections_with_body": n_body, "detections_with_imu": n_imu,
        "body_frames": int(body["frame_index"].shape[0]),
        "phone_to_pc_ns": offset, "max_imu_gap_ns": int(max_gap_ns),
        "t_first_utc_ns": int(used.min()) if used.size else None,
        "t_last_utc_ns": int(used.max()) if used.size else None,
    }
    return CalibrationObservations(trackers=trackers), source


def imu_take(session: Session, *, from_ns: int | None = None, rate_hz: float | None = None,
             max_gap_ns: int = MAX_IMU_GAP_NS) -> tuple[ImuTake, np.ndarray]:
    """The session's samples on a common uniform grid → (`ImuTake` (t_s from the grid start),
    grid `(T,)` UTC ns). The grid spans the trackers' common time range (at/after `from_ns`)
    at `rate_hz` (default the profile's); each tracker takes its nearest sample within
    `max_gap_ns` (NaN otherwise); gyro is kept when the tracker reports it."""
    profile = session.profile
    samples = session.samples()
    streams = split_by_tracker(samples)
    streams = {k: v for k, v in streams.items() if k in profile.trackers and v[0].size}
    if not streams:
        return ImuTake(np.zeros(0), {}), np.zeros(0, np.int64)
    rate = float(rate_hz or profile.rate_hz)
    t0 = max(int(v[0][0]) for v in streams.values())
    t1 = min(int(v[0][-1]) for v in streams.values())
    if from_ns is not None:
        t0 = max(t0, int(from_ns))
    step = int(round(1e9 / rate))
    grid = np.arange(t0, t1 + 1, step, dtype=np.int64) if t1 >= t0 else np.zeros(0, np.int64)
    gyro_all = np.asarray(samples.gyro_rps, np.float64)
    out: dict[int, TrackerStream] = {}
    for tid, (t, q, rows) in sorted(streams.items()):
        idx, valid, _ = nearest_indices(grid, t, max_gap_ns)
        qq = np.full((grid.size, 4), np.nan)
        qq[valid] = q[idx[valid]]
        g = gyro_all[rows]
        gyro = None
        if g.size and np.all(np.isfinite(g)):
            gyro = np.full((grid.size, 3), np.nan)
            gyro[valid] = g[idx[valid]]
        out[tid] = TrackerStream(quat_wxyz=qq, gyro_rps=gyro)
    return ImuTake((grid - grid[0]) / 1e9 if grid.size else np.zeros(0), out), grid


def _has_vision(session_dir: Path) -> bool:
    det = session_dir / DETECTIONS_RELPATH
    return det.is_file() and (session_dir / BODY_RELPATH).is_file() and \
        _read_ipc(det).num_rows > 0


def _has_gyro(take: ImuTake) -> bool:
    return bool(take.trackers) and all(s.gyro_rps is not None for s in take.trackers.values())


def available_methods(session: Session, *, from_ns: int | None = None) -> list[str]:
    """The methods this session's data allows ("vision", "pose", "motion"), best first."""
    out = []
    if _has_vision(session.path):
        out.append("vision")
    take, _ = imu_take(session, from_ns=from_ns)
    if take.trackers and find_still_windows(take):
        out.append("pose")
        if _has_gyro(take):
            out.append("motion")
    return out


# ---------------------------------------------------------------------------------------------
# methods


def _still_window(take: ImuTake, session_dir: Path) -> tuple[int, int]:
    windows = find_still_windows(take) if take.trackers else []
    if not windows:
        cfg = StillnessConfig()
        raise RoshiError(
            f"has no still window (every tracker turning slower than {cfg.max_rate_rps:g} rad/s "
            f"for {cfg.min_duration_s:g} s) for the pose method", path=session_dir,
            hint="hold an N-pose still for 2 s and give its time with --from, or use "
                 "--method vision with an imported calibration recording")
    return min(windows, key=lambda w: w[0])


def _pose(session: Session, from_ns: int | None, profile: HardwareProfile
          ) -> tuple[CalibrationResult, dict[str, Any], ImuTake, tuple[int, int], list[str]]:
    take, grid = imu_take(session, from_ns=from_ns)
    window = _still_window(take, session.path)
    notes: list[str] = []
    nominal = None
    facing = None
    pelvis = profile.tracker_id("pelvis") if "pelvis" in profile.trackers.values() else None
    prior = list_versions(session.path)
    if prior and pelvis is not None:
        last = load_version(session.path, prior[-1]["version"])
        R = last.R_B_S.get(pelvis)
        if R is not None and np.all(np.isfinite(R)):
            nominal = {pelvis: R}
            notes.append(f"body heading from v{last.version}'s pelvis mounting")
    if nominal is None:
        facing = 0.0
        notes.append("body heading taken as 0 in the pelvis IMU world (a global yaw; all "
                     "IMU worlds assumed to share one heading)")
    try:
        res = solve_pose_calibration(take, profile, window, pose="n_pose",
                                     worlds="common_heading", R_B_S_nominal=nominal,
                                     facing_heading_rad=facing)
    except ValueError as e:
        raise RoshiError(f"cannot run the pose method ({e})", path=session.path) from None
    a, b = window
    source = {"data": "session samples, N-pose still window", "pose": "n_pose",
              "worlds": "common_heading", "window_samples": int(b - a),
              "t_first_utc_ns": int(grid[a]), "t_last_utc_ns": int(grid[b - 1]),
              "grid_rate_hz": float(profile.rate_hz)}
    return res, source, take, window, notes


def _resolve_from(from_t: str | None, session: Session) -> int | None:
    if from_t is None:
        return None
    try:
        return resolve_at(from_t, int(session.manifest["started_utc_ns"]))
    except RoshiError as e:
        raise RoshiError(e.detail, field="--from") from None


def _no_vision_error(session: Session, from_ns: int | None) -> RoshiError:
    what = (f"has no tag detections with body rotations ({DETECTIONS_RELPATH} and "
            f"{BODY_RELPATH}), so the vision method cannot run")
    methods = available_methods(session, from_ns=from_ns)
    p = str(session.path)
    if "pose" in methods:
        cmds = " or ".join(f"`roshi calibrate {p} --method {m}`" for m in methods)
        return RoshiError(f"{what}; the data allows the {' and '.join(methods)} method"
                          f"{'s' if len(methods) > 1 else ''}: run {cmds}", path=session.path)
    return RoshiError(f"{what}, and no still window of ≥ 1 s (needed by the pose and motion "
                      "methods); no calibration method fits this data", path=session.path,
                      hint=f"import a RoSHI calibration recording (roshi import roshi REC "
                           f"--session NEW) and run `roshi calibrate NEW`, or record a take that "
                           f"starts with an N-pose held still for 2 s and run `roshi calibrate "
                           f"{p} --method pose`")


def _write_export(path: str | Path, result: CalibrationResult) -> Path:
    out = Path(path)
    text = json.dumps(result.to_reference_json(), indent=2, allow_nan=False) + "\n"
    atomic_write_bytes(out, text.encode())
    return out


def calibrate_session(session_dir: str | Path, *, method: Method | None = None,
                      from_t: str | None = None, export_json: str | Path | None = None,
                      profile: HardwareProfile | None = None) -> CalibrationOutcome:
    """Calibrate a session and store the result as a new version (see the module docstring).

    Args:
        session_dir: the session folder.
        method: "vision", "pose", "motion", or None (vision when the data allows it, else a
            one-line RoshiError naming the method the data allows and the command to run).
        from_t: seconds from the take start ("12.5") or an ISO-8601 UTC time: only data
            at/after it is used, and the version applies from it (default: the session start).
        export_json: also write the reference-layout imu_calibration.json there.
        profile: hardware profile (default: the one recorded in the manifest).

    Raises RoshiError / InputFileError (one line) for user-caused problems.
    """
    if method not in (None, "vision", "pose", "motion"):
        raise RoshiError(f"is {method!r}; use vision, pose or motion", field="--method")
    session = open_session(session_dir)
    prof = profile or session.profile
    from_ns = _resolve_from(from_t, session)
    if export_json is not None and not Path(export_json).parent.is_dir():
        raise InputFileError("folder does not exist", path=Path(export_json).parent,
                             field="--export-json")
    if method is None:
        if not _has_vision(session.path):
            raise _no_vision_error(session, from_ns)
        method = "vision"
    notes: list[str] = []
    if method == "vision":
        if not _has_vision(session.path):
            raise RoshiError(f"has no tag detections with body rotations ({DETECTIONS_RELPATH} "
                             f"and {BODY_RELPATH})", path=session.path,
                             hint="import a RoSHI calibration recording (roshi import roshi), "
                                  "or use --method pose")
        obs, source = vision_observations(session, from_ns=from_ns)
        if source["detections_count"] == 0:
            raise RoshiError("has no tag detections at/after --from", path=session.path,
                             field="--from")
        result = solve_vision_calibration(obs, prof)
    elif method == "pose":
        result, source, _, _, notes = _pose(session, from_ns, prof)
    else:
        prior, source, take, window, notes = _pose(session, from_ns, prof)
        if not _has_gyro(take):
            raise RoshiError("has trackers without gyro samples; the motion method needs them",
                             path=session.path, hint="use --method pose")
        try:
            mc = solve_motion_calibration(take, prof, moving=(0, int(take.t_s.shape[0])),
                                          standing=window, prior=prior)
        except ValueError as e:
            raise RoshiError(f"cannot run the motion method ({e})", path=session.path) from None
        result = mc.result
        source = {**source, "data": "session samples: whole take (hinge axes) + still window",
                  "hinges": {k: {"num_samples": int(h.num_samples),
                                 "residual_ratio": (float(h.residual_ratio)
                                                    if np.isfinite(h.residual_ratio) else None)}
                             for k, h in mc.hinges.items()}}
    applies = int(session.manifest["started_utc_ns"]) if from_ns is None else from_ns
    n = add_version(session.path, result, method=method, applies_from_ns=applies, source=source)
    export = _write_export(export_json, result) if export_json is not None else None
    return CalibrationOutcome(version=n, method=method, result=result,
                              path=version_path(session.path, n), applies_from_utc_ns=applies,
                              source=source, export_path=export, notes=tuple(notes))

