"""A pose method's output (`PoseResult`) and its files in the session.

    <session>/pose/<method>/pose.npz         arrays (below), written atomically
    <session>/pose/<method>/provenance.json  what the result depends on, written atomically after
                                             the npz (the same document is inside the npz)

`pose.npz` (numpy, `np.load(path, allow_pickle=False)`):

| key | shape, dtype | meaning |
|---|---|---|
| `format` | () str | "roshi-pose" |
| `format_version` | () int64 | 1 |
| `method` | () str | the method name |
| `t_ns` | (T,) int64 | UTC ns of each frame |
| `body_quats` | (T, 21, 4) float64 | wxyz local rotations of joints 1..21 (SMPL convention) |
| `T_world_root` | (T, 7) float64 | pelvis joint pose in the SLAM world [qw qx qy qz tx ty tz] |
| `joints_world` | (T, 22, 3) float32 | joint positions, metres, SLAM world |
| `contacts` | (T, 21) float32 | contact probability of joints 1..21 in [0, 1] |
| `valid` | (T,) bool | frames the method could produce from its inputs |
| `skeleton` | () str | `Skeleton.to_dict()` as JSON |
| `provenance` | () str | the provenance document as JSON |

Provenance (JSON object): `format` "roshi-pose-provenance", `method`, `params` (the method's
parameters after defaults), `prior` ({path, sha256} or null), `calibration_versions` (used),
`software` ({roshi, python, numpy, torch}), `input_digest` (`PoseInputs.input_digest()`),
`created_utc`, `created_utc_ns`, `frames`, `valid_frames`, `inputs` (the inputs' `info`:
clock offset, heading estimate, floor source), `skeleton_source`, plus method-specific keys.
"""

from __future__ import annotations

import io
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.body.skeleton import Skeleton
from roshi_engine.errors import InputFileError

__all__ = [
    "RESULT_DIR",
    "POSE_FILE",
    "PROVENANCE_FILE",
    "RESULT_FORMAT",
    "RESULT_FORMAT_VERSION",
    "PoseResult",
    "software_versions",
    "base_provenance",
    "make_pose_result",
    "result_dir",
    "strict_json",
    "list_pose_results",
    "save_pose_result",
    "read_pose_npz",
    "load_pose_result",
]

RESULT_DIR = "pose"
"""Folder of the pose results inside a session."""
POSE_FILE = "pose.npz"
PROVENANCE_FILE = "provenance.json"
RESULT_FORMAT = "roshi-pose"
RESULT_FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class PoseResult:
    """Body motion of a take on T frames (module docstring for the file layout)."""

    t_ns: np.ndarray
    """(T,) int64 UTC ns."""
    body_quats: np.ndarray
    """(T, 21, 4) float64 wxyz local joint rotations (joints 1..21), SMPL convention."""
    T_world_root: np.ndarray
    """(T, 7) float64 pelvis joint pose in the world (rotation = pelvis bone R_world_B[0])."""
    joints_world: np.ndarray
    """(T, 22, 3) float32 joint positions, metres."""
    contacts: np.ndarray
    """(T, 21) float32 contact probabilities in [0, 1] of joints 1..21 (feet: joints 7, 8, 10, 11
    at indices 6, 7, 9, 10)."""
    valid: np.ndarray
    """(T,) bool."""
    skeleton: Skeleton
    """Betas, bone lengths, offsets, T_head_cpf."""
    method: str
    """The method name (one of `pose.methods.METHOD_NAMES`)."""
    provenance: dict[str, Any] = field(default_factory=dict)
    """JSON-ready: method, params, prior, calibration versions, software, input_digest, ..."""

    def __post_init__(self) -> None:
        T = int(np.shape(self.t_ns)[0])
        casts = {"t_ns": (np.int64, (T,)), "body_quats": (np.float64, (T, 21, 4)),
                 "T_world_root": (np.float64, (T, 7)), "joints_world": (np.float32, (T, 22, 3)),
                 "contacts": (np.float32, (T, 21)), "valid": (bool, (T,))}
        for name, (dtype, shape) in casts.items():
            a = np.asarray(getattr(self, name), dtype=dtype)
            if a.shape != shape:
                raise ValueError(f"PoseResult.{name} must have shape {shape}, not {a.shape}")
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def R_world_B(self) -> np.ndarray:
        """(T, 22, 3, 3) global bone rotations (root rotation composed with the local ones)."""
        from roshi_engine.body.fk import local_to_global
        from roshi_engine.geometry.so3 import quat_to_matrix
        return local_to_global(quat_to_matrix(self.T_world_root[:, :4]),
                               quat_to_matrix(self.body_quats))


def _dist_version(name: str) -> str | None:
    try:
        from importlib.metadata import PackageNotFoundError, version
        try:
            return version(name)
        except PackageNotFoundError:
            return None
    except ImportError:  # pragma: no cover
        return None


def software_versions() -> dict[str, str | None]:
    """Versions of roshi, Python, numpy and torch (torch from its package metadata, without
    importing it)."""
    from roshi_engine import __version__
    return {"roshi": __version__, "python": platform.python_version(),
            "numpy": np.__version__, "torch": _dist_version("torch")}


def base_provenance(inputs: Any, method: str, config: Any, *,
                    params: dict[str, Any] | None = None,
                    prior: dict[str, Any] | None = None) -> dict[str, Any]:
    """The provenance every method records (module docstring); `inputs` a `PoseInputs`,
    `config` a `pose.methods.MethodConfig`; `params` the method's parameters after defaults
    (default: `config.params`); methods add their own keys to the returned dict."""
    now = time.time_ns()
    from roshi_engine.session.manifest import utc_iso
    return {
        "format": "roshi-pose-provenance",
        "method": method,
        "params": dict(config.params if params is None else params),
        "seed": int(config.seed),
        "device": str(config.device),
        "prior": prior,
        "calibration_versions": inputs.versions_used(),
        "software": software_versions(),
        "input_digest": inputs.input_digest(),
        "created_utc": utc_iso(now),
        "created_utc_ns": now,
        "frames": len(inputs),
        "rate_hz": inputs.rate_hz,
        "floor_z": float(inputs.floor_z),
        "skeleton_source": inputs.skeleton.source,
        "inputs": inputs.info,
    }


def make_pose_result(inputs: Any, *, method: str, R_world_root: np.ndarray,
                     t_world_root: np.ndarray, R_local: np.ndarray, valid: np.ndarray,
                     contacts: np.ndarray, provenance: dict[str, Any]) -> PoseResult:
    """A `PoseResult` from root rotations (T, 3, 3), root positions (T, 3) and local rotations
    (T, 21, 3, 3) on `inputs`' grid: joints by forward kinematics on `inputs.skeleton`, quaternions
    from the matrices; `valid` (T,) and `contacts` (T, 21) as given; `provenance` gets
    `valid_frames`."""
    from roshi_engine.body.fk import fk_numpy
    from roshi_engine.geometry.so3 import matrix_to_quat
    joints, _ = fk_numpy(R_world_root, t_world_root, R_local, inputs.skeleton.offsets_m)
    T_root = np.concatenate([matrix_to_quat(R_world_root), np.asarray(t_world_root)], axis=-1)
    prov = dict(provenance)
    prov["valid_frames"] = int(np.count_nonzero(valid))
    return PoseResult(t_ns=inputs.t_ns, body_quats=matrix_to_quat(R_local), T_world_root=T_root,
                      joints_world=joints.astype(np.float32),
                      contacts=np.clip(contacts, 0.0, 1.0), valid=valid,
                      skeleton=inputs.skeleton, method=method, provenance=prov)


# --------------------------------------------------------------------------------------------
# files


def result_dir(session_dir: str | Path, method: str) -> Path:
    """`<session>/pose/<method>/`."""
    if not method or "/" in method or "\\" in method or method.startswith("."):
        raise ValueError(f"bad method name {method!r}")
    return Path(session_dir) / RESULT_DIR / method


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def strict_json(doc: Any) -> str:
    """Compact, key-sorted JSON of `doc` (numpy scalars/arrays and paths converted, NaN/inf ->
    null), as stored in the npz files."""
    def clean(x: Any) -> Any:  # NaN/inf -> null, so the JSON stays strict
        if isinstance(x, float) and not np.isfinite(x):
            return None
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x
    return json.dumps(clean(json.loads(json.dumps(doc, default=_json_default))),
                      allow_nan=False, sort_keys=True)


def save_pose_result(session_dir: str | Path, result: PoseResult) -> Path:
    """Write `<session>/pose/<method>/pose.npz` and then `provenance.json`, each atomically;
    returns the npz path. An earlier result of the same method is replaced."""
    from roshi_engine.session.manifest import atomic_write_bytes
    out = result_dir(session_dir, result.method)
    out.mkdir(parents=True, exist_ok=True)
    prov = strict_json(result.provenance)
    buf = io.BytesIO()
    np.savez(buf, format=np.array(RESULT_FORMAT), format_version=np.int64(RESULT_FORMAT_VERSION),
             method=np.array(result.method), t_ns=result.t_ns, body_quats=result.body_quats,
             T_world_root=result.T_world_root, joints_world=result.joints_world,
             contacts=result.contacts, valid=result.valid,
             skeleton=np.array(json.dumps(result.skeleton.to_dict())), provenance=np.array(prov))
    path = out / POSE_FILE
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_bytes(out / PROVENANCE_FILE,
                       (json.dumps(json.loads(prov), indent=2, sort_keys=True) + "\n").encode())
    return path


def _read_provenance(folder: Path) -> dict[str, Any] | None:
    try:
        doc = json.loads((folder / PROVENANCE_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return doc if isinstance(doc, dict) else None


def list_pose_results(session_dir: str | Path) -> list[dict[str, Any]]:
    """The session's saved results, oldest first: `{method, path, created_utc_ns,
    input_digest, params}` per `pose/<method>/pose.npz` (created time from provenance.json,
    else the file's modification time)."""
    root = Path(session_dir) / RESULT_DIR
    out = []
    if not root.is_dir():
        return out
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        npz = folder / POSE_FILE
        if not npz.is_file():
            continue
        prov = _read_provenance(folder) or {}
        created = prov.get("created_utc_ns")
        if not isinstance(created, int):
            created = npz.stat().st_mtime_ns
        out.append({"method": folder.name, "path": npz, "created_utc_ns": int(created),
                    "input_digest": prov.get("input_digest"), "params": prov.get("params"),
                    "provenance": prov})
    return sorted(out, key=lambda e: e["created_utc_ns"])


def _field(data: Any, key: str, path: Path, dtype: Any, shape: tuple[int | None, ...]
           ) -> np.ndarray:
    if key not in data.files:
        raise InputFileError("missing array", path=path, field=key)
    try:
        a = data[key]
    except ValueError as e:  # an object array (would need pickle)
        raise InputFileError(f"cannot be read without pickle ({e})", path=path,
                             field=key) from None
    ok = a.ndim == len(shape) and all(s is None or s == n for s, n in zip(shape, a.shape))
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InputFileError(f"has shape {a.shape}, expected {want}", path=path, field=key)
    if dtype is str:
        if a.dtype.kind != "U":
            raise InputFileError(f"must be a unicode string, not {a.dtype}", path=path, field=key)
        return a
    return a.astype(dtype)


def read_pose_npz(path: str | Path) -> PoseResult:
    """Read and validate one `pose.npz` (InputFileError naming the file and field)."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputFileError("missing (no such file)", path=path) from None
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not a readable npz file ({e})", path=path) from None
    with data:
        fmt = str(_field(data, "format", path, str, ()))
        if fmt != RESULT_FORMAT:
            raise InputFileError(f"is {fmt!r}, not {RESULT_FORMAT!r}", path=path, field="format")
        t = _field(data, "t_ns", path, np.int64, (None,))
        T = t.shape[0]
        arrays = {"body_quats": (np.float64, (T, 21, 4)), "T_world_root": (np.float64, (T, 7)),
                  "joints_world": (np.float32, (T, 22, 3)), "contacts": (np.float32, (T, 21)),
                  "valid": (bool, (T,))}
        got = {k: _field(data, k, path, d, s) for k, (d, s) in arrays.items()}
        method = str(_field(data, "method", path, str, ()))
        try:
            sk = Skeleton.from_dict(json.loads(str(_field(data, "skeleton", path, str, ()))))
            prov = json.loads(str(_field(data, "provenance", path, str, ())))
        except (ValueError, KeyError, TypeError) as e:
            raise InputFileError(f"skeleton/provenance is not valid ({e})", path=path,
                                 field="skeleton") from None
    return PoseResult(t_ns=t, skeleton=sk, method=method, provenance=prov, **got)


def load_pose_result(session_dir: str | Path, method: str | None = None) -> PoseResult:
    """The session's result of `method`, or (None) the most recently created one."""
    session = Path(session_dir)
    if method is not None:
        path = result_dir(session, method) / POSE_FILE
        if not path.is_file():
            raise InputFileError(f"has no pose result of method {method!r}", path=session,
                                 hint=f"run roshi process {session} --method {method}")
        return read_pose_npz(path)
    results = list_pose_results(session)
    if not results:
        raise InputFileError("has no pose result", path=session,
                             hint=f"run roshi process {session} --method METHOD first")
    return read_pose_npz(results[-1]["path"])
