"""Files of a retargeted take: the tracker CSV and the motion npz.

CSV (the layout of the LAFAN1 G1 retargets that BeyondMimic-style motion trackers read): no
header, one row per frame at the take's frame rate, comma-separated, 7 + n columns:
`x, y, z` of the floating base (m, world, floor at z = 0), its orientation as a unit quaternion
`qx, qy, qz, qw` (xyzw, normalised; the first frame has qw >= 0 and no sign flips between
frames), then the n joint angles (rad) in the MJCF's joint order
(29 for the G1). The frame rate is not in the file: it is the `--fps` the take was written at.

npz (`motion.npz`, for the episode exporter; `np.load(..., allow_pickle=False)`):
- `joint_names` (n,) unicode: the hinge joints in qpos order;
- `qpos` (T, 7 + n) float64: MuJoCo qpos (base xyz, base quaternion **wxyz**, joints);
- `t_ns` (T,) int64 frame times (UTC ns for a session);
- `fps` () float64;
- `robot` () unicode; `metadata` () unicode JSON (provenance: model path + sha256, scale,
  solver settings, source pose method).
Writes are atomic (a temporary file renamed into place).
"""

from __future__ import annotations

import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import quat_normalize, quat_wxyz_to_xyzw, quat_xyzw_to_wxyz

__all__ = [
    "qpos_to_csv_rows",
    "csv_rows_to_qpos",
    "write_motion_csv",
    "read_motion_csv",
    "write_motion_npz",
    "read_motion_npz",
    "atomic_write_bytes",
]

NPZ_KEYS = ("joint_names", "qpos", "t_ns", "fps", "robot", "metadata")


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write `data` to `path` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def qpos_to_csv_rows(qpos: np.ndarray) -> np.ndarray:
    """(T, 7 + n) qpos (wxyz base quaternion) -> (T, 7 + n) CSV rows (normalised xyzw)."""
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] < 7:
        raise ValueError(f"qpos must be (T, 7 + n), got {q.shape}")
    quat = quat_normalize(q[:, 3:7])
    # signs: the first frame with w >= 0, then each quaternion in the hemisphere of the previous
    # one (no sign flips between frames, so per-component interpolation stays valid)
    if len(quat):
        flip = np.concatenate([[quat[0, 0] < 0], np.sum(quat[1:] * quat[:-1], axis=1) < 0])
        sign = np.where(np.logical_xor.accumulate(flip), -1.0, 1.0)
        quat = quat * sign[:, None]
    return np.concatenate([q[:, :3], quat_wxyz_to_xyzw(quat), q[:, 7:]], axis=1)


def csv_rows_to_qpos(rows: np.ndarray) -> np.ndarray:
    """Inverse of `qpos_to_csv_rows`."""
    r = np.asarray(rows, dtype=np.float64)
    return np.concatenate([r[:, :3], quat_normalize(quat_xyzw_to_wxyz(r[:, 3:7])), r[:, 7:]],
                          axis=1)


def write_motion_csv(path: str | Path, qpos: np.ndarray) -> Path:
    """Write the tracker CSV (module docstring) from (T, 7 + n) qpos; returns the path."""
    rows = qpos_to_csv_rows(qpos)
    buf = io.StringIO()
    np.savetxt(buf, rows, fmt="%.9g", delimiter=",")
    return atomic_write_bytes(path, buf.getvalue().encode("ascii"))


def read_motion_csv(path: str | Path, num_joints: int | None = None) -> np.ndarray:
    """(T, 7 + n) qpos (wxyz) from a tracker CSV; `InputFileError` for a malformed file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as e:
        raise InputFileError(f"cannot be read ({e})", path=path) from None
    rows = []
    width = None
    for i, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            vals = [float(x) for x in line.split(",")]
        except ValueError:
            raise InputFileError("has a non-numeric value (the CSV has no header)", path=path,
                                 field=f"line {i}") from None
        if width is None:
            width = len(vals)
        if len(vals) != width:
            raise InputFileError(f"has {len(vals)} columns, line 1 has {width}", path=path,
                                 field=f"line {i}")
        rows.append(vals)
    if not rows:
        raise InputFileError("has no rows", path=path)
    if width is None or width < 8 or (num_joints is not None and width != 7 + num_joints):
        want = "7 + joints" if num_joints is None else str(7 + num_joints)
        raise InputFileError(f"has {width} columns, expected {want}", path=path, field="line 1")
    return csv_rows_to_qpos(np.array(rows))


def write_motion_npz(path: str | Path, *, qpos: np.ndarray,
                     joint_names: tuple[str, ...] | list[str],
                     t_ns: np.ndarray, fps: float, robot: str,
                     metadata: dict[str, Any] | None = None) -> Path:
    """Write `motion.npz` (module docstring); returns the path."""
    q = np.asarray(qpos, dtype=np.float64)
    names = np.asarray(list(joint_names), dtype=np.str_)
    if q.ndim != 2 or q.shape[1] != 7 + names.size:
        raise ValueError(f"qpos must be (T, {7 + names.size}), got {q.shape}")
    t = np.asarray(t_ns, dtype=np.int64)
    if t.shape != (q.shape[0],):
        raise ValueError(f"t_ns must be ({q.shape[0]},), got {t.shape}")
    buf = io.BytesIO()
    np.savez(buf, joint_names=names, qpos=q, t_ns=t, fps=np.float64(fps), robot=np.str_(robot),
             metadata=np.str_(json.dumps(metadata or {}, sort_keys=True, default=str)))
    return atomic_write_bytes(path, buf.getvalue())


def read_motion_npz(path: str | Path) -> dict[str, Any]:
    """The arrays of a `motion.npz`, checked (keys, shapes); `metadata` parsed from JSON."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not a readable npz ({e})", path=path) from None
    missing = [k for k in NPZ_KEYS if k not in data]
    if missing:
        raise InputFileError(f"lacks {', '.join(missing)}", path=path, field=missing[0])
    names = tuple(str(n) for n in data["joint_names"])
    q = np.asarray(data["qpos"], dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 7 + len(names):
        raise InputFileError(f"qpos is {q.shape}, expected (T, {7 + len(names)})", path=path,
                             field="qpos")
    t = np.asarray(data["t_ns"])
    if t.shape != (q.shape[0],) or t.dtype != np.int64:
        raise InputFileError(f"t_ns is {t.dtype}{t.shape}, expected int64 ({q.shape[0]},)",
                             path=path, field="t_ns")
    try:
        meta = json.loads(str(data["metadata"]))
    except ValueError:
        raise InputFileError("is not JSON", path=path, field="metadata") from None
    return {"joint_names": names, "qpos": q, "t_ns": t, "fps": float(data["fps"]),
            "robot": str(data["robot"]), "metadata": meta}
