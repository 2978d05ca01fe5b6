"""AMASS-style SMPL-H motion (`roshi export S --format amass --out FILE.npz`).

The npz holds the keys of an AMASS SMPL-H ("SMPL+H G") file, loadable with
`np.load(path, allow_pickle=False)`:

- `poses` (T, 156) float64 axis-angle (rad): root orientation (3) + 21 body joints x 3 (SMPL order,
  joints 1..21) + 2 x 15 hand joints x 3 (left then right; zero: roshi does not observe hands);
- `trans` (T, 3) float64 metres: the SMPL-H model translation (below);
- `betas` (16,) float64 SMPL-H shape; `dmpls` (T, 8) zeros (no soft-tissue coefficients);
- `mocap_framerate` () float64 Hz; `gender` () str "neutral";
- roshi extras (AMASS loaders ignore unknown keys): `timestamps_ns` (T,) int64 UTC, `valid` (T,)
  bool, `pelvis_offset_m` (3,) the rest pelvis joint subtracted from `trans`, `metadata` ()
  str JSON (method, provenance, skeleton source, frame conventions).

Frames. AMASS worlds are Z up, like roshi's SLAM world, and the SMPL-H model's own frame is
Y up (x left, y up, z forward: the canonical body frame), so the root orientation is the world <-
pelvis rotation `R_world_B[0]` as it stands (for an upright subject it contains the +90 deg turn
about x that stands a Y-up model up in a Z-up world). Body joints are the SMPL local rotations.

`trans`. SMPL-H poses its mesh about the rest pelvis joint `J_0(betas)` (the regressed pelvis in
the model frame) and then adds `trans`, so the posed pelvis joint lies at `J_0(betas) + trans`:
`trans = p_world_pelvis - J_0(betas)` (J_0 is *not* rotated by the root orientation). roshi's
skeletons carry bone offsets, not the model-frame pelvis, so `pelvis_offset_m` defaults to zero
and `trans` is then the pelvis joint's world position itself: posing an SMPL-H model with these
parameters places the whole body shifted by `J_0(betas)` (the rest pelvis joint of the model
file, a few decimetres from the mesh origin, mostly along the model's -y). Pass
`pelvis_offset_m = J_0(betas)` (regressed from the SMPL-H model file) to get exact AMASS `trans`.
Frames the pose method did not solve hold the previous valid frame (`valid` marks them).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.errors import InputFileError
from roshi_engine.export.formats.motion import BodyMotion, filled_motion
from roshi_engine.geometry.so3 import quat_to_rotvec

__all__ = ["POSE_DIM", "NUM_HAND_JOINTS", "amass_arrays", "write_amass", "read_amass",
           "export_amass"]

POSE_DIM = 156
"""Length of an SMPL-H pose vector: 3 root + 21 x 3 body + 30 x 3 hands."""
NUM_HAND_JOINTS = 30
"""SMPL-H hand joints (15 per hand)."""
_REQUIRED = ("poses", "trans", "betas", "mocap_framerate", "gender")


def amass_arrays(motion: BodyMotion, *, pelvis_offset_m: np.ndarray | None = None,
                 gender: str = "neutral") -> dict[str, np.ndarray]:
    """The npz arrays (module docstring) of `motion`."""
    m = filled_motion(motion)
    T = len(m)
    offset = np.zeros(3) if pelvis_offset_m is None else np.asarray(pelvis_offset_m, np.float64)
    if offset.shape != (3,):
        raise ValueError(f"pelvis_offset_m must be (3,), got {offset.shape}")
    poses = np.zeros((T, POSE_DIM))
    poses[:, :3] = quat_to_rotvec(m.T_world_root[:, :4])
    poses[:, 3:66] = quat_to_rotvec(m.body_quats).reshape(T, 63)
    meta = {
        "format": "roshi-amass", "format_version": 1,
        "method": m.method, "skeleton_source": m.skeleton_source,
        "world": "roshi SLAM world, Z up, metres",
        "trans": ("pelvis joint world position minus pelvis_offset_m (SMPL-H: J_0(betas)); "
                  "pelvis_offset_m is zero unless given"),
        "hands": "zero (not observed)",
        "provenance": m.provenance,
    }
    return {
        "poses": poses,
        "trans": m.T_world_root[:, 4:] - offset,
        "betas": m.betas.astype(np.float64),
        "dmpls": np.zeros((T, 8)),
        "mocap_framerate": np.array(m.fps, dtype=np.float64),
        "gender": np.array(gender),
        "timestamps_ns": m.t_ns.astype(np.int64),
        "valid": m.valid.astype(bool),
        "pelvis_offset_m": offset,
        "metadata": np.array(json.dumps(meta, default=str)),
    }


def write_amass(motion: BodyMotion, out: str | Path, *,
                pelvis_offset_m: np.ndarray | None = None) -> Path:
    """Write `motion` as an AMASS-style npz at `out` (atomically: `<out>.tmp`, then rename)."""
    out = Path(out)
    arrays = amass_arrays(motion, pelvis_offset_m=pelvis_offset_m)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(out)
    return out


def read_amass(path: str | Path) -> dict[str, Any]:
    """Read an AMASS(-style) SMPL-H npz (`allow_pickle=False`) and check its keys and shapes.

    Returns a dict of numpy arrays; `mocap_framerate` as float and `gender` as str. Raises
    `InputFileError` naming the file and key on a missing key or a wrong shape."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise InputFileError("missing (no such file)", path=path) from None
    except (ValueError, OSError) as e:
        raise InputFileError(f"is not a pickle-free npz ({e})", path=path) from None
    for key in _REQUIRED:
        if key not in data:
            raise InputFileError("missing key", path=path, field=key)
    poses = data["poses"]
    if poses.ndim != 2 or poses.shape[1] not in (POSE_DIM, 72, 165):
        raise InputFileError(f"has shape {poses.shape}, expected (T, 156)", path=path,
                             field="poses")
    if data["trans"].shape != (poses.shape[0], 3):
        raise InputFileError(f"has shape {data['trans'].shape}, expected ({poses.shape[0]}, 3)",
                             path=path, field="trans")
    data["mocap_framerate"] = float(data["mocap_framerate"])
    data["gender"] = str(data["gender"])
    if "metadata" in data:
        data["metadata"] = json.loads(str(data["metadata"]))
    return data


def export_amass(session_dir: str | Path, out: str | Path, *, fps: float | None = 30.0,
                 method: str | None = None, pelvis_offset_m: np.ndarray | None = None,
                 **options: Any) -> Path:
    """`roshi export SESSION --format amass`: the session's pose result as AMASS-style npz."""
    from roshi_engine.export.formats.session_io import prepare_out, reject_options, session_motion
    reject_options(options, "amass")
    motion = session_motion(session_dir, method=method, fps=fps)
    return write_amass(motion, prepare_out(out), pelvis_offset_m=pelvis_offset_m)
