"""Export formats other than npz (docs/export.md); each module is imported only when used.

- `amass`: AMASS-style SMPL-H npz (`export_amass`, `read_amass`).
- `bvh_writer`: BVH, Y up, centimetres, SMPL joint names (`export_bvh`, `write_bvh`).
- `csv_export`: one row per frame (`export_csv`, `read_csv_export`).
- `mcap_export`: MCAP with ROS 2 messages (`export_mcap`, `read_mcap_export`); `cdr`: the
  vectorised CDR encoder it uses.
- `robot_episode`: LeRobot v2.1-style episode folder (`export_robot_episode`,
  `read_robot_episode`), with `egocentric_video` (frame matching, re-encoding) and `face_blur`.
- `motion`: `BodyMotion`, the plain arrays every writer takes; `session_io`: what the
  `export_*` functions read from a session.

Every `export_*` function has the signature of `roshi_engine.export.FORMATS`:
`fn(session_dir, out, *, fps=30.0, method=None, **options) -> Path`.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FORMAT_OPTIONS", "check_format_options"]

FORMAT_OPTIONS: dict[str, tuple[str, ...]] = {
    "robot-episode": ("robot", "task", "video", "blur_faces", "consent"),
    "mcap": ("imu",),
}
"""Format -> the keyword options (CLI flags) its `export_*` function takes beyond fps/method."""


def check_format_options(fmt: str, options: dict[str, Any]) -> None:
    """Raise `RoshiError` naming the flag when an option that was given does not apply to
    `fmt` (e.g. `--blur-faces` with `--format csv`)."""
    from roshi_engine.errors import RoshiError
    allowed = FORMAT_OPTIONS.get(fmt, ())
    for key in options:
        if key not in allowed:
            raise RoshiError(f"does not apply to --format {fmt}",
                             field="--" + ("no-imu" if key == "imu" else key.replace("_", "-")))
