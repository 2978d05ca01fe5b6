"""`roshi retarget`: a session's body motion -> robot motion files + readiness report.

    retarget_session(SESSION | EXPORT.npz, robot="unitree_g1", out=PATH, fps=30, robot_model=None)

Input: a session folder (its pose result, `roshi_engine.pose.result.load_pose_result`; `method`
picks one, default the most recent) or an npz export (`roshi export --format npz`). The motion
is resampled to `fps` (slerp / linear), invalid frames are filled with the last valid one (and
counted in the report), bone rotations are composed from the local rotations, and
`ik.retarget_motion` solves the robot motion.

Outputs:
- `out` (`--out PATH`): the tracker CSV (`io` module; a `.npz` suffix writes the npz there and
  the CSV beside it); beside it `<stem>.npz` (motion npz) and `<stem>.report.json`;
- for a session also `<session>/retarget/<robot>/motion.npz` and `report.json` (read back with
  `report.load_readiness_report(session, robot)`; the episode exporter reads motion.npz).
Segments of the report: the session's markers, else fixed chunks (`report` module).
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.export.retarget.ik import RetargetConfig, RetargetResult, retarget_motion
from roshi_engine.export.retarget.io import atomic_write_bytes, write_motion_csv, write_motion_npz
from roshi_engine.export.retarget.model import load_robot_model
from roshi_engine.export.retarget.report import (ReadinessThresholds, format_report,
                                                 readiness_report, report_path,
                                                 segments_from_markers)
from roshi_engine.export.retarget.robots import get_robot
from roshi_engine.geometry.so3 import quat_to_matrix

__all__ = ["RetargetOutcome", "load_source_motion", "retarget_session"]


@dataclass(frozen=True)
class RetargetOutcome:
    """What `retarget_session` did."""

    result: RetargetResult
    report: dict[str, Any]
    files: dict[str, Path]
    """"csv", "npz", "report" beside `out`; "session_npz", "session_report" for a session."""
    source: str
    invalid_frames: int

    def lines(self) -> list[str]:
        r = self.result
        out = [f"retargeted {r.num_frames} frames at {r.fps:g} fps to {r.model.spec.display_name} "
               f"(scale {r.targets.scale:.3f}; IK {r.num_frames / max(r.solve_s, 1e-9):.0f} "
               f"frames/s; model {r.model.path or r.model.source})"]
        if self.invalid_frames:
            out.append(f"  {self.invalid_frames} input frames were invalid (held from the last "
                       "valid frame)")
        out += format_report(self.report)
        out += [f"  wrote {k}: {p}" for k, p in self.files.items()]
        return out


def _motion_from_export(path: Path) -> Any:
    from roshi_engine.body.skeleton import default_skeleton
    from roshi_engine.export.formats.motion import BodyMotion
    from roshi_engine.export.npz import read_export_npz

    d = read_export_npz(path)
    meta = d["metadata"]
    return BodyMotion(t_ns=d["timestamps_ns"], body_quats=d["body_quats"],
                      T_world_root=d["T_world_root"], joints_world=d["joints_world"],
                      offsets_m=default_skeleton().offsets_m, betas=d["betas"],
                      contacts=d["contacts"], valid=d["valid"],
                      method=str(meta.get("method", "")),
                      provenance=dict(meta.get("provenance", {}) or {}))


def load_source_motion(source: str | Path, method: str | None = None) -> tuple[Any, bool]:
    """(BodyMotion, is_session) of a session folder or an npz export."""
    from roshi_engine.export.formats.motion import load_session_motion

    p = Path(source)
    if p.is_dir():
        return load_session_motion(p, method), True
    if p.is_file() and p.suffix == ".npz":
        return _motion_from_export(p), False
    if not p.exists():
        raise InputFileError("does not exist", path=p, hint="give a session folder or an npz "
                             "export (roshi export SESSION --format npz)")
    raise InputFileError("is neither a session folder nor an npz export", path=p)


def _out_paths(out: Path) -> dict[str, Path]:
    if out.suffix == ".npz":
        return {"csv": out.with_suffix(".csv"), "npz": out,
                "report": out.with_name(out.stem + ".report.json")}
    return {"csv": out, "npz": out.with_suffix(".npz"),
            "report": out.with_name(out.stem + ".report.json")}


def _software() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("roshi", "mujoco", "mink", "numpy", "daqp"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            pass
    return out


def retarget_session(source: str | Path, *, robot: str = "unitree_g1",
                     out: str | Path | None = None, fps: float = 30.0,
                     robot_model: str | Path | None = None, method: str | None = None,
                     config: RetargetConfig | None = None,
                     thresholds: ReadinessThresholds | None = None) -> RetargetOutcome:
    """Retarget a session's (or an npz export's) body motion (module docstring)."""
    from roshi_engine.export.formats.motion import filled_motion, resample_motion

    spec = get_robot(robot)
    if not fps > 0:
        raise RoshiError(f"must be > 0, got {fps}", field="--fps")
    motion, is_session = load_source_motion(source, method)
    if out is None and not is_session:
        raise RoshiError("is needed when the input is not a session", field="--out")
    rm = load_robot_model(spec, robot_model)
    motion = filled_motion(resample_motion(motion, fps))
    invalid = int((~motion.valid).sum())
    q_world_B = motion.global_quats()
    result = retarget_motion(motion.joints_world, quat_to_matrix(q_world_B), motion.contacts,
                             fps, rm, config=config, t_ns=motion.t_ns)

    th = thresholds or ReadinessThresholds()
    markers: list[dict[str, Any]] = []
    if is_session:
        from roshi_engine.session.markers import read_events

        markers = [e for e in read_events(source) if e.get("kind") == "marker"]
    segments = segments_from_markers(motion.t_ns, markers, fps, th.segment_s)
    report = readiness_report(result, segments=segments, thresholds=th)
    report["source"] = {"path": str(source), "kind": "session" if is_session else "npz",
                        "pose_method": motion.method, "invalid_frames": invalid,
                        "segments_from": "markers" if markers else "chunks"}

    provenance = dict(result.provenance)
    provenance.update({
        "format": "roshi-retarget", "source": str(source), "pose_method": motion.method,
        "pose_input_digest": motion.provenance.get("input_digest"),
        "fps": float(fps), "invalid_frames": invalid, "software": _software(),
        "created_utc_ns": time.time_ns(), "readiness_pass": report["pass"]})
    files: dict[str, Path] = {}
    report_text = json.dumps(report, indent=2, allow_nan=False).encode("utf-8")

    def write_npz(path: Path) -> Path:
        return write_motion_npz(path, qpos=result.qpos, joint_names=result.joint_names,
                                t_ns=result.t_ns, fps=fps, robot=spec.name, metadata=provenance)

    if out is not None:
        paths = _out_paths(Path(out))
        files["csv"] = write_motion_csv(paths["csv"], result.qpos)
        files["npz"] = write_npz(paths["npz"])
        files["report"] = atomic_write_bytes(paths["report"], report_text)
    if is_session:
        folder = Path(source) / "retarget" / spec.name
        files["session_npz"] = write_npz(folder / "motion.npz")
        files["session_report"] = atomic_write_bytes(report_path(source, spec.name), report_text)
    return RetargetOutcome(result=result, report=report, files=files, source=str(source),
                           invalid_frames=invalid)

