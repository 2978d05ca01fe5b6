"""CSV export of the body motion (`roshi export S --format csv --out FILE.csv`).

One header line, then one row per frame, comma separated, UTF-8, "\\n" line ends; 159 columns:

- `timestamp_ns`: UTC nanoseconds (integer);
- `valid`: 1 when the pose method solved the frame, else 0 (its values may be `nan`);
- `root_qw, root_qx, root_qy, root_qz`: pelvis orientation R_world_B[0], wxyz;
- `root_tx, root_ty, root_tz`: pelvis joint position, world, metres;
- `<joint>_x, <joint>_y, <joint>_z` for the 22 SMPL joints (`topology.JOINT_NAMES` order),
  world, metres;
- `<joint>_qw, <joint>_qx, <joint>_qy, <joint>_qz` for joints 1..21 (`left_hip` ...
  `right_wrist`): local rotation (SMPL convention), wxyz.

World = the SLAM world (Z up, metres). Floats are written with 9 significant digits (`%.9g`:
sub-micrometre for positions within a kilometre), missing values as `nan`. Any CSV reader
loads it (`numpy.genfromtxt(path, delimiter=",", names=True)`, pandas `read_csv`);
`read_csv_export` reads it back into arrays and checks the header.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.body.topology import JOINT_NAMES, NUM_JOINTS
from roshi_engine.errors import InputFileError
from roshi_engine.export.formats.motion import BodyMotion

__all__ = ["csv_header", "write_csv", "read_csv_export", "export_csv"]


def csv_header() -> list[str]:
    """The 159 column names, in order (module docstring)."""
    cols = ["timestamp_ns", "valid", "root_qw", "root_qx", "root_qy", "root_qz",
            "root_tx", "root_ty", "root_tz"]
    cols += [f"{n}_{a}" for n in JOINT_NAMES for a in "xyz"]
    cols += [f"{n}_q{a}" for n in JOINT_NAMES[1:] for a in "wxyz"]
    return cols


def write_csv(motion: BodyMotion, out: str | Path) -> Path:
    """Write `motion` as CSV at `out` (atomically: `<out>.tmp`, then rename)."""
    out = Path(out)
    T = len(motion)
    floats = np.concatenate([motion.T_world_root, motion.joints_world.reshape(T, -1),
                             motion.body_quats.reshape(T, -1)], axis=1)
    buf = io.StringIO()
    buf.write(",".join(csv_header()) + "\n")
    body = io.StringIO()
    np.savetxt(body, floats, fmt="%.9g", delimiter=",")
    prefix = [f"{int(t)},{int(v)}," for t, v in zip(motion.t_ns, motion.valid)]
    rows = body.getvalue().splitlines()
    buf.write("".join(p + r + "\n" for p, r in zip(prefix, rows)))
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, out)
    return out


def read_csv_export(path: str | Path) -> dict[str, np.ndarray]:
    """Read a file written by `write_csv`: dict with `timestamps_ns` (T,) int64, `valid` (T,)
    bool, `T_world_root` (T, 7), `joints_world` (T, 22, 3), `body_quats` (T, 21, 4).

    Raises `InputFileError` naming the file and the column or line that is wrong."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputFileError("missing (no such file)", path=path) from None
    lines = text.splitlines()
    if not lines:
        raise InputFileError("is empty (no header)", path=path)
    header = lines[0].split(",")
    expected = csv_header()
    if header != expected:
        bad = next((i for i, (a, b) in enumerate(zip(header, expected)) if a != b),
                   min(len(header), len(expected)))
        name = expected[bad] if bad < len(expected) else header[bad]
        raise InputFileError(f"header differs from the roshi CSV layout at column {bad + 1}",
                             path=path, field=name, hint="see docs/export.md#csv")
    T = len(lines) - 1
    ts = np.empty(T, np.int64)
    valid = np.empty(T, bool)
    vals = np.empty((T, len(expected) - 2))
    for i, line in enumerate(lines[1:]):
        parts = line.split(",")
        if len(parts) != len(expected):
            raise InputFileError(f"has {len(parts)} values, expected {len(expected)}", path=path,
                                 field=f"line {i + 2}")
        try:
            ts[i] = int(parts[0])
            valid[i] = parts[1] == "1"
            vals[i] = np.array(parts[2:], dtype=np.float64)
        except ValueError as e:
            raise InputFileError(f"has a value that is not a number ({e})", path=path,
                                 field=f"line {i + 2}") from None
    n_pos = NUM_JOINTS * 3
    return {"timestamps_ns": ts, "valid": valid, "T_world_root": vals[:, :7],
            "joints_world": vals[:, 7:7 + n_pos].reshape(T, NUM_JOINTS, 3),
            "body_quats": vals[:, 7 + n_pos:].reshape(T, NUM_JOINTS - 1, 4)}


def export_csv(session_dir: str | Path, out: str | Path, *, fps: float | None = 30.0,
               method: str | None = None, **options: Any) -> Path:
    """`roshi export SESSION --format csv`: the session's pose result as CSV."""
    from roshi_engine.export.formats.session_io import prepare_out, reject_options, session_motion
    reject_options(options, "csv")
    return write_csv(session_motion(session_dir, method=method, fps=fps), prepare_out(out))
