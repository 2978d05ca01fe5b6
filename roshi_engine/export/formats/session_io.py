"""What the exporters read from a session folder, in the shapes the array-level writers take.

- `session_motion`: the pose result (`pose.result.load_pose_result`) as a `BodyMotion` on an
  `fps` grid;
- `session_head`: `imports/<kind>/head_trajectory.arrow` (kinds `HEAD_IMPORTS`, first found);
- `session_imu`: every tracker's samples (`session.open_session(...).samples()`) per segment,
  UTC time `t_utc_ns` (arrival time where that is unset);
- `session_markers`: the marker events, by time;
- `session_facts`: id, path, created time, subject, notes and consent from the manifest
  (`extra.consent`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.export.formats.mcap_export import HeadPoses, ImuStream
from roshi_engine.export.formats.motion import BodyMotion, load_session_motion, resample_motion

__all__ = ["HEAD_IMPORTS", "session_motion", "session_head", "session_imu", "session_markers",
           "session_facts", "prepare_out", "reject_options"]

HEAD_IMPORTS = ("aria", "roshi_reference", "tum")
"""Import folders searched for `head_trajectory.arrow`, in order."""


def session_motion(session_dir: str | Path, *, method: str | None = None,
                   fps: float | None = None) -> BodyMotion:
    """The session's pose result (`method`; None = the most recent) resampled to `fps`
    (None: its own rate)."""
    return resample_motion(load_session_motion(session_dir, method), fps)


def session_head(session_dir: str | Path) -> HeadPoses | None:
    """The head trajectory of the first import that has one, or None."""
    from roshi_engine.aria.head import read_head_trajectory
    for kind in HEAD_IMPORTS:
        p = Path(session_dir) / "imports" / kind / "head_trajectory.arrow"
        if p.is_file():
            h = read_head_trajectory(p)
            return HeadPoses(t_ns=h.t_utc_ns, Ts_world_cpf=h.Ts_world_cpf, valid=h.valid)
    return None


def session_imu(session_dir: str | Path) -> dict[str, ImuStream]:
    """Segment -> that tracker's samples (trackers not in the manifest's map are named
    `tracker_<id>`); empty when the session has no samples file."""
    from roshi_engine.session.reader import open_session
    session = open_session(session_dir, recover=False)
    if not (session.path / "samples.arrow").is_file():
        return {}
    s = session.samples()
    names = session.trackers
    t = np.where(s.t_utc_ns >= 0, s.t_utc_ns, s.t_arrival_ns).astype(np.int64)
    out: dict[str, ImuStream] = {}
    for tid in np.unique(s.tracker_id):
        sel = np.flatnonzero(s.tracker_id == tid)
        sel = sel[np.argsort(t[sel], kind="stable")]
        out[names.get(int(tid), f"tracker_{int(tid)}")] = ImuStream(
            t_ns=t[sel], quat_wxyz=s.quat_wxyz[sel], gyro_rps=s.gyro_rps[sel],
            accel_mps2=s.accel_mps2[sel], accuracy_rad=s.accuracy_rad[sel])
    return out


def session_markers(session_dir: str | Path) -> list[dict[str, Any]]:
    """The session's marker events (`t_utc_ns`, `label`, ...), sorted by time."""
    from roshi_engine.session.markers import read_events
    return sorted((e for e in read_events(session_dir) if e.get("kind") == "marker"),
                  key=lambda e: int(e["t_utc_ns"]))


def session_facts(session_dir: str | Path) -> dict[str, Any]:
    """Manifest facts an export carries: id, path, created_utc, started_utc_ns, subject, notes,
    consent (`extra.consent`, None when absent)."""
    from roshi_engine.session.manifest import read_manifest
    m = read_manifest(session_dir)
    extra = m.get("extra") or {}
    return {"id": m.get("id"), "path": str(Path(session_dir).resolve()),
            "created_utc": m.get("created_utc"), "started_utc_ns": m.get("started_utc_ns"),
            "subject": m.get("subject"), "notes": m.get("notes", ""),
            "consent": extra.get("consent") if isinstance(extra, dict) else None}


def prepare_out(out: str | Path) -> Path:
    """`out` as a Path, its parent folder created."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    return out


def reject_options(options: dict[str, Any], fmt: str) -> None:
    """Raise `RoshiError` for an option that was set (not None/False) but does not apply to
    format `fmt`."""
    from roshi_engine.errors import RoshiError
    for k, v in options.items():
        if v is not None and v is not False:
            raise RoshiError(f"does not apply to --format {fmt}",
                             field="--" + k.replace("_", "-"))
