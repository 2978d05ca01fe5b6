"""The npz export of a processed take (`roshi export SESSION --format npz`).

One `.npz` (numpy, readable with `np.load(path, allow_pickle=False)`), SLAM world (Z up),
metres, UTC nanoseconds, quaternions wxyz, SMPL 22-joint topology:

| key | shape, dtype | meaning |
|---|---|---|
| `timestamps_ns` | (T,) int64 | UTC ns of each frame, a regular grid at `fps` |
| `joints_world` | (T, 22, 3) float32 | joint positions |
| `T_world_root` | (T, 7) float64 | pelvis joint pose [qw qx qy qz tx ty tz] |
| `body_quats` | (T, 21, 4) float64 | local rotations of joints 1..21 |
| `contacts` | (T, 21) float32 | contact probabilities of joints 1..21 |
| `valid` | (T,) bool | frames the method produced from valid inputs |
| `betas` | (16,) float64 | SMPL-H shape (zeros for the default skeleton) |
| `bone_lengths` | (21,) float64 | metres, bone from each joint's parent to joints 1..21 |
| `metadata` | () unicode | JSON: format, method, fps, source rate, joint names, skeleton, provenance |

Resampling to `fps` (default 30; a grid from the first frame, step 1e9/fps ns, up to the last
frame): slerp for `body_quats` and the root rotation, linear for the root translation and the
joints, nearest frame for `valid` and `contacts`. At the source rate the arrays are copied.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.body.topology import JOINT_NAMES
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.geometry.so3 import quat_normalize, quat_slerp

__all__ = ["EXPORT_FORMAT", "EXPORT_FORMAT_VERSION", "EXPORT_KEYS", "resample_pose_arrays",
           "export_npz", "read_export_npz"]

EXPORT_FORMAT = "roshi-pose-npz"
EXPORT_FORMAT_VERSION = 1
EXPORT_KEYS: tuple[str, ...] = ("timestamps_ns", "joints_world", "T_world_root", "body_quats",
                                "contacts", "valid", "betas", "bone_lengths", "metadata")
"""Keys of the export (the contract)."""


def _grid(t: np.ndarray, fps: float) -> np.ndarray:
    step = 1e9 / fps
    n = int(np.floor((int(t[-1]) - int(t[0])) / step + 1e-9)) + 1
    return int(t[0]) + np.round(np.arange(n) * step).astype(np.int64)


def resample_pose_arrays(t_ns: np.ndarray, arrays: dict[str, np.ndarray], fps: float
                         ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Resample `arrays` (keys body_quats, T_world_root, joints_world, contacts, valid; first
    axis T on `t_ns`) to a regular `fps` grid (module docstring for the rules)."""
    t = np.asarray(t_ns, np.int64)
    if t.size < 2:
        return t.copy(), {k: np.array(v) for k, v in arrays.items()}
    g = _grid(t, fps)
    hi = np.clip(np.searchsorted(t, g, side="right"), 1, t.size - 1)
    lo = hi - 1
    u = ((g - t[lo]) / np.maximum(t[hi] - t[lo], 1).astype(np.float64)).clip(0.0, 1.0)
    near = np.where(u <= 0.5, lo, hi)

    def slerp(q: np.ndarray) -> np.ndarray:
        w = u.reshape((-1,) + (1,) * (q.ndim - 2))
        return quat_normalize(quat_slerp(q[lo], q[hi], np.broadcast_to(w, q[lo].shape[:-1])))

    def lerp(x: np.ndarray) -> np.ndarray:
        w = u.reshape((-1,) + (1,) * (x.ndim - 1))
        return (1.0 - w) * x[lo] + w * x[hi]

    root = np.asarray(arrays["T_world_root"], np.float64)
    out = {
        "body_quats": slerp(np.asarray(arrays["body_quats"], np.float64)),
        "T_world_root": np.concatenate([slerp(root[:, :4]), lerp(root[:, 4:])], axis=-1),
        "joints_world": lerp(np.asarray(arrays["joints_world"], np.float64)).astype(np.float32),
        "contacts": np.asarray(arrays["contacts"], np.float32)[near],
        "valid": np.asarray(arrays["valid"], bool)[near],
    }
    return g, out


def export_npz(session_dir: str | Path, out: str | Path, *, fps: float | None = 30.0,
               method: str | None = None) -> Path:
    """Write the session's pose result (`method`, or the most recent) as the npz export at
    `fps` Hz (None: the result's own rate) to `out`, atomically; returns `out`."""
    from roshi_engine.pose.result import load_pose_result
    from roshi_engine.session.manifest import atomic_write_bytes
    if fps is not None and not (np.isfinite(fps) and 0 < fps <= 1000):
        raise RoshiError(f"must be a frame rate in (0, 1000] Hz, not {fps}", field="--fps")
    res = load_pose_result(session_dir, method)
    t = res.t_ns
    src_rate = float(1e9 / np.median(np.diff(t))) if t.size > 1 else 30.0
    arrays = {"body_quats": res.body_quats, "T_world_root": res.T_world_root,
              "joints_world": res.joints_world, "contacts": res.contacts, "valid": res.valid}
    if fps is None or abs(fps - src_rate) <= 1e-6 * fps:
        t_out, arr = t.copy(), {k: np.array(v) for k, v in arrays.items()}
        fps_out = src_rate
    else:
        t_out, arr = resample_pose_arrays(t, arrays, float(fps))
        fps_out = float(fps)
    meta = {
        "format": EXPORT_FORMAT, "format_version": EXPORT_FORMAT_VERSION,
        "method": res.method, "session": str(session_dir), "fps": fps_out,
        "source_rate_hz": src_rate, "frames": int(t_out.shape[0]),
        "world": "SLAM world, Z up, metres; quaternions wxyz; UTC nanoseconds",
        "joint_names": list(JOINT_NAMES), "skeleton": res.skeleton.to_dict(),
        "provenance": res.provenance,
    }
    from roshi_engine.pose.result import strict_json
    buf = io.BytesIO()
    np.savez(buf, timestamps_ns=t_out.astype(np.int64),
             joints_world=arr["joints_world"].astype(np.float32),
             T_world_root=arr["T_world_root"].astype(np.float64),
             body_quats=arr["body_quats"].astype(np.float64),
             contacts=arr["contacts"].astype(np.float32), valid=arr["valid"].astype(bool),
             betas=np.asarray(res.skeleton.betas, np.float64),
             bone_lengths=np.asarray(res.skeleton.bone_lengths, np.float64),
             metadata=np.array(strict_json(meta)))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, buf.getvalue())
    return out


def read_export_npz(path: str | Path) -> dict[str, Any]:
    """Read and validate an npz export: a dict of the `EXPORT_KEYS` arrays, with `metadata`
    parsed into a dict. A missing key, wrong shape/dtype or bad metadata raises
    `InputFileError` naming the file and the key."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputFileError("missing (no such file)", path=path) from None
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not a readable npz file ({e})", path=path) from None
    if not hasattr(data, "files"):
        raise InputFileError("is a .npy array, not an npz export", path=path)
    out: dict[str, Any] = {}
    with data:
        for key in EXPORT_KEYS:
            if key not in data.files:
                raise InputFileError("missing key of a roshi npz export", path=path, field=key)
            try:
                out[key] = data[key]
            except ValueError as e:
                raise InputFileError(f"cannot be read without pickle ({e})", path=path,
                                     field=key) from None
    T = out["timestamps_ns"].shape[0] if out["timestamps_ns"].ndim == 1 else -1
    spec = {"timestamps_ns": ("i", (T,)), "joints_world": ("f", (T, 22, 3)),
            "T_world_root": ("f", (T, 7)), "body_quats": ("f", (T, 21, 4)),
            "contacts": ("f", (T, 21)), "valid": ("b", (T,)), "betas": ("f", (16,)),
            "bone_lengths": ("f", (21,)), "metadata": ("U", ())}
    for key, (kind, shape) in spec.items():
        a = out[key]
        if a.dtype.kind != kind or a.shape != shape:
            raise InputFileError(f"has dtype {a.dtype} and shape {a.shape}, expected kind "
                                 f"{kind!r} and shape {shape}", path=path, field=key)
    if T > 1 and np.any(np.diff(out["timestamps_ns"]) <= 0):
        raise InputFileError("timestamps must increase", path=path, field="timestamps_ns")
    try:
        meta = json.loads(str(out["metadata"]))
    except json.JSONDecodeError as e:
        raise InputFileError(f"is not JSON ({e.msg})", path=path, field="metadata") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise InputFileError(f"is not a {EXPORT_FORMAT} metadata document", path=path,
                             field="metadata")
    out["metadata"] = meta
    return out
