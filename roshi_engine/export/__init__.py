"""Exports of a processed take (`roshi export SESSION --format F`).

The format table `FORMATS` maps a format name to its module, function and file extension; each
function is called as `fn(session_dir, out, *, fps=..., method=..., **options) -> Path` and
imported only when that format is asked for. `export_session` is the one call behind the CLI;
the default output is `<session>/exports/<method>.<ext>` (`default_output`).
Formats: npz (`export.npz`, docs/pose.md#npz-export-contract); amass, bvh, csv, mcap,
robot-episode (`export.formats`, docs/export.md).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from roshi_engine.errors import RoshiError

__all__ = ["ExportFormat", "FORMATS", "EXPORT_DIR", "default_output", "export_session"]

EXPORT_DIR = "exports"
"""Folder of the default outputs inside a session."""


@dataclass(frozen=True)
class ExportFormat:
    """One row of the format table."""

    module: str
    """Module holding the writer (imported lazily)."""
    function: str
    """`fn(session_dir, out, *, fps, method, **options) -> Path`."""
    ext: str
    """File extension of the default output (without the dot)."""
    description: str = ""


FORMATS: dict[str, ExportFormat] = {
    "npz": ExportFormat("roshi_engine.export.npz", "export_npz", "npz",
                        "numpy arrays: joints, root, local rotations, contacts, metadata"),
    # formats/ (docs/export.md)
    "amass": ExportFormat("roshi_engine.export.formats.amass", "export_amass", "amass.npz",
                          "AMASS-style SMPL-H npz: poses (T,156), trans, betas, framerate"),
    "bvh": ExportFormat("roshi_engine.export.formats.bvh_writer", "export_bvh", "bvh",
                        "BVH, Y up, centimetres, SMPL joint names (Blender, MotionBuilder)"),
    "csv": ExportFormat("roshi_engine.export.formats.csv_export", "export_csv", "csv",
                        "one row per frame: time, root pose, 22 joints, 21 local quaternions"),
    "mcap": ExportFormat("roshi_engine.export.formats.mcap_export", "export_mcap", "mcap",
                         "ROS 2 MCAP: /tf body tree, joints, head pose, tracker Imu, markers"),
    "robot-episode": ExportFormat("roshi_engine.export.formats.robot_episode",
                                  "export_robot_episode", "episode",
                                  "LeRobot v2.1-style episode folder (parquet + json, video)"),
}
"""Format name -> writer. Add a row to add a format (the CLI's --format choices follow)."""


def default_output(session_dir: str | Path, fmt: str, method: str | None) -> Path:
    """`<session>/exports/<method or 'pose'>.<ext>`."""
    return Path(session_dir) / EXPORT_DIR / f"{method or 'pose'}.{FORMATS[fmt].ext}"


def export_session(session_dir: str | Path, fmt: str, out: str | Path | None = None, *,
                   fps: float | None = 30.0, method: str | None = None, **options: Any) -> Path:
    """Export the session's pose result (`method`, or the most recent) in format `fmt` to
    `out` (default `default_output`); returns the written path."""
    if fmt not in FORMATS:
        raise RoshiError(f"unknown export format {fmt!r}; use one of {', '.join(sorted(FORMATS))}",
                         field="--format")
    row = FORMATS[fmt]
    if method is None:
        from roshi_engine.pose.result import list_pose_results
        results = list_pose_results(session_dir)
        method = results[-1]["method"] if results else None
    target = Path(out) if out is not None else default_output(session_dir, fmt, method)
    fn = getattr(importlib.import_module(row.module), row.function)
    return fn(session_dir, target, fps=fps, method=method, **options)
