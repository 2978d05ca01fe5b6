"""Training data for the motion prior: BVH mocap clips -> cached per-frame arrays -> 128-frame windows.

Per clip (`clip_arrays`, read with `evaluation.skeleton_map.read_bvh_as_smpl`, 30 fps expected):
- `quats_local` (T, 21, 4) float32 wxyz: SMPL local joint rotations (`body.fk.global_to_local`);
- `T_world_cpf` (T, 7) float64: the CPF from the mocap head joint and the `T_head_cpf` of
  `default_skeleton(height)` (`body.fk.cpf_pose`); the height is estimated from the clip (the
  95th percentile of the head joint's height above the floor over the template's head fraction);
- `contacts` (T, 21) uint8: 1 where an ankle or foot joint (joints 7, 8, 10, 11) is both slow
  (< `CONTACT_SPEED_M_S`) and low (within `CONTACT_HEIGHT_M` of its planted height, the clip's
  10th percentile height above the floor); other joints 0;
- `floor_z` (): the floor height, `skeleton_map.floor_height` (lowest foot joints) minus
  `FOOT_JOINT_ABOVE_FLOOR_M`.
Betas are zeros (the prior is trained for roshi's default skeleton).

`build_cache` writes all clips into one .npz (no pickle; arrays concatenated over clips with
`clip_start`/`clip_len` indices, `names` as a unicode array and a `meta` JSON string carrying
the file list with sizes and mtimes); `load_or_build_cache` reuses it when the file list and the
preprocessing version are unchanged, so the ~900 Bandai Namco files are parsed once.

`WindowSampler.sample(B)` draws windows of `window` frames (clip chosen with probability
proportional to its length, start uniform; shorter clips are padded by repeating their last frame
and masked), applies augmentation (random yaw about world Z; left/right mirroring with
probability `mirror_prob`) and returns torch float32 tensors: x0 (B, W, x_dim), cond (B, W, 22),
mask (B, W) bool.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from roshi_engine.body.fk import cpf_pose, global_to_local
from roshi_engine.body.skeleton import TEMPLATE_HEIGHT_M, default_skeleton, pelvis_height_m, rest_joints
from roshi_engine.body.topology import HEAD, MIRROR
from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import matrix_to_quat, quat_multiply, quat_to_matrix
from roshi_engine.geometry.torch_so3 import quat_to_matrix as quat_to_matrix_t
from roshi_engine.pose.prior.conditioning import cpf_conditioning
from roshi_engine.pose.prior.layout import pack_x

__all__ = [
    "CACHE_VERSION",
    "CONTACT_SPEED_M_S",
    "CONTACT_HEIGHT_M",
    "FOOT_JOINT_ABOVE_FLOOR_M",
    "CONTACT_JOINTS",
    "ClipData",
    "clip_arrays",
    "select_clips",
    "build_cache",
    "load_or_build_cache",
    "TrainingData",
    "WindowSampler",
]

CACHE_VERSION = 1
"""Bumped whenever the preprocessing changes (a cache of another version is rebuilt)."""
CONTACT_SPEED_M_S = 0.25
"""A foot joint slower than this (m/s, central differences) may be in contact."""
CONTACT_HEIGHT_M = 0.04
"""... and it must be within this height (m) of its planted height."""
FOOT_JOINT_ABOVE_FLOOR_M = 0.04
"""Foot (toe) joint centre above the sole when planted (m): the floor lies this far below the
lowest foot joints."""
CONTACT_JOINTS: tuple[int, ...] = (7, 8, 10, 11)
"""SMPL joints labelled with contacts (ankles, feet); indices 6, 7, 9, 10 of the 21 contacts."""

_MIRROR_LOCAL = np.array(MIRROR[1:]) - 1           # local index k=j-1 -> mirrored local index
_HEAD_FRACTION = None


def _head_fraction() -> float:
    """Head-joint height above the floor over the standing height, for the template."""
    global _HEAD_FRACTION
    if _HEAD_FRACTION is None:
        sk = default_skeleton(TEMPLATE_HEIGHT_M)
        _HEAD_FRACTION = (pelvis_height_m(sk) + rest_joints(sk)[HEAD, 1]) / TEMPLATE_HEIGHT_M
    return _HEAD_FRACTION


@dataclass(frozen=True)
class ClipData:
    """One clip's training arrays (module docstring)."""

    name: str
    quats_local: np.ndarray   # (T, 21, 4) float32 wxyz
    T_world_cpf: np.ndarray   # (T, 7) float64
    contacts: np.ndarray      # (T, 21) uint8
    floor_z: float
    height_m: float
    fps: float


def clip_arrays(path: str | Path, name: str | None = None) -> ClipData:
    """Read one BVH clip and compute its training arrays (module docstring)."""
    from roshi_engine.evaluation.skeleton_map import floor_height, read_bvh_as_smpl

    m = read_bvh_as_smpl(path)
    if m.num_frames < 2:
        raise InputFileError("has fewer than 2 frames", path=path, field="Frames")
    R_world_B = quat_to_matrix(m.R_world_B)                       # (T, 22, 3, 3)
    _, R_local = global_to_local(R_world_B)
    joints = np.asarray(m.joints_world, dtype=np.float64)
    floor_feet = floor_height(m)
    floor_z = floor_feet - FOOT_JOINT_ABOVE_FLOOR_M
    head_h = float(np.percentile(joints[:, HEAD, 2] - floor_z, 95))
    height = float(np.clip(head_h / _head_fraction(), 1.2, 2.2))
    sk = default_skeleton(height)
    T_world_cpf = cpf_pose(R_world_B, joints, sk.T_head_cpf)
    # contacts
    vel = np.gradient(joints[:, list(CONTACT_JOINTS)], axis=0) * m.fps     # (T, 4, 3)
    speed = np.linalg.norm(vel, axis=-1)
    h = joints[:, list(CONTACT_JOINTS), 2] - floor_feet
    planted = np.clip(np.percentile(h, 10, axis=0), 0.0, 0.12)
    contact = (speed < CONTACT_SPEED_M_S) & (h < planted + CONTACT_HEIGHT_M)
    contacts = np.zeros((m.num_frames, 21), dtype=np.uint8)
    contacts[:, [j - 1 for j in CONTACT_JOINTS]] = contact
    return ClipData(name=name or Path(path).name,
                    quats_local=matrix_to_quat(R_local).astype(np.float32),
                    T_world_cpf=T_world_cpf, contacts=contacts, floor_z=float(floor_z),
                    height_m=height, fps=float(m.fps))


# --------------------------------------------------------------------------------------------
# Clip selection
# --------------------------------------------------------------------------------------------


def _all_bvh(dirs: Sequence[str | Path]) -> list[tuple[Path, str]]:
    """(path, name relative to its root dir) for every .bvh under `dirs` (files allowed too)."""
    out: list[tuple[Path, str]] = []
    for d in dirs:
        d = Path(d)
        if d.is_file():
            out.append((d, d.name))
        elif d.is_dir():
            out.extend((p, p.relative_to(d).as_posix()) for p in sorted(d.rglob("*.bvh")))
        else:
            raise InputFileError("does not exist", path=d, field="--bvh")
    return out


def select_clips(dirs: Sequence[str | Path], *, split_file: str | Path | None = None,
                 split: str = "train", include: Sequence[str] = (), exclude: Sequence[str] = (),
                 exclude_styles: Sequence[str] = ()) -> list[tuple[Path, str]]:
    """The training clips: every .bvh under `dirs`, kept when
    - `split_file` (JSON {"train": [...], "dev": [...], "test": [...]}, entries relative paths or
      file names) lists it under `split`; without a split file, the Bandai Namco benchmark split
      (`evaluation.dataset.split_of`) is applied to files whose names follow it (others are kept);
    - it matches one of the `include` globs (if any) and none of the `exclude` globs (matched
      against the relative path and the file name);
    - its style (the Bandai Namco name's style part) is not in `exclude_styles`.
    Returns (path, relative name) pairs sorted by name."""
    clips = _all_bvh(dirs)
    if split_file is not None:
        try:
            doc = json.loads(Path(split_file).read_text())
            wanted = doc[split]
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputFileError(f"cannot read split {split!r}: {err}", path=split_file,
                                 field=split) from None
        keys = {str(w) for w in wanted} | {Path(str(w)).name for w in wanted}
        clips = [(p, n) for p, n in clips if n in keys or p.name in keys]
    else:
        from roshi_engine.evaluation.dataset import split_of
        clips = [(p, n) for p, n in clips if split_of(p.name) in (None, split)]
    if include:
        clips = [(p, n) for p, n in clips
                 if any(fnmatch.fnmatch(n, g) or fnmatch.fnmatch(p.name, g) for g in include)]
    if exclude:
        clips = [(p, n) for p, n in clips
                 if not any(fnmatch.fnmatch(n, g) or fnmatch.fnmatch(p.name, g) for g in exclude)]
    if exclude_styles:
        from roshi_engine.evaluation.dataset import parse_clip_name
        bad = set(exclude_styles)
        clips = [(p, n) for p, n in clips
                 if (c := parse_clip_name(p.name)) is None or c.style not in bad]
    return sorted(clips, key=lambda pn: pn[1])


# --------------------------------------------------------------------------------------------
# Cache
# --------------------------------------------------------------------------------------------


def _file_list_meta(clips: Sequence[tuple[Path, str]]) -> list[list]:
    out = []
    for p, n in clips:
        st = p.stat()
        out.append([n, int(st.st_size), int(st.st_mtime_ns)])
    return out


def _cache_key(files: list[list]) -> str:
    h = hashlib.sha256(json.dumps({"version": CACHE_VERSION, "files": files}).encode())
    return h.hexdigest()


def build_cache(clips: Sequence[tuple[Path, str]], out: str | Path, *,
                log: Callable[[str], None] | None = None) -> Path:
    """Preprocess `clips` and write them into one .npz at `out` (atomic). Unreadable clips are
    skipped (listed in the meta's "skipped"). Returns `out`."""
    out = Path(out)
    log = log or (lambda s: None)
    datas: list[ClipData] = []
    skipped: list[list[str]] = []
    t0 = time.monotonic()
    for i, (p, n) in enumerate(clips):
        try:
            datas.append(clip_arrays(p, n))
        except (InputFileError, ValueError) as err:
            skipped.append([n, str(err)])
        if (i + 1) % 100 == 0 or i + 1 == len(clips):
            log(f"preprocessed {i + 1}/{len(clips)} clips ({time.monotonic() - t0:.0f} s)")
    if not datas:
        raise InputFileError("none of the clips could be read", path=str(clips[0][0]) if clips
                             else None, field="--bvh")
    lens = np.array([d.quats_local.shape[0] for d in datas], dtype=np.int64)
    files = _file_list_meta(clips)
    meta = {"version": CACHE_VERSION, "key": _cache_key(files), "files": files,
            "skipped": skipped, "frames": int(lens.sum()), "clips": len(datas),
            "fps": sorted({d.fps for d in datas})}
    arrays = {
        "quats_local": np.concatenate([d.quats_local for d in datas]),
        "T_world_cpf": np.concatenate([d.T_world_cpf for d in datas]),
        "contacts": np.concatenate([d.contacts for d in datas]),
        "clip_start": np.concatenate([[0], np.cumsum(lens)[:-1]]).astype(np.int64),
        "clip_len": lens,
        "floor_z": np.array([d.floor_z for d in datas]),
        "height_m": np.array([d.height_m for d in datas]),
        "names": np.array([d.name for d in datas]),
        "meta": np.array(json.dumps(meta)),
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, out)
    return out


@dataclass(frozen=True)
class TrainingData:
    """The cached arrays (see `build_cache`), in memory."""

    quats_local: np.ndarray
    T_world_cpf: np.ndarray
    contacts: np.ndarray
    clip_start: np.ndarray
    clip_len: np.ndarray
    floor_z: np.ndarray
    height_m: np.ndarray
    names: tuple[str, ...]
    meta: dict
    path: str

    @property
    def num_frames(self) -> int:
        return int(self.clip_len.sum())

    @property
    def num_clips(self) -> int:
        return int(self.clip_len.shape[0])

    @classmethod
    def load(cls, path: str | Path) -> TrainingData:
        try:
            with np.load(path, allow_pickle=False) as z:
                arrs = {k: z[k] for k in z.files}
            meta = json.loads(str(arrs.pop("meta")))
            names = tuple(str(n) for n in arrs.pop("names"))
            return cls(names=names, meta=meta, path=str(path), **arrs)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputFileError(f"not a prior training cache: {err}", path=path) from None


def load_or_build_cache(clips: Sequence[tuple[Path, str]], cache: str | Path, *,
                        log: Callable[[str], None] | None = None) -> TrainingData:
    """The cache at `cache` when it holds exactly `clips` (names, sizes, mtimes) at the current
    `CACHE_VERSION`; else rebuild it."""
    log = log or (lambda s: None)
    cache = Path(cache)
    if not clips:
        raise InputFileError("no training clips selected (check --bvh, --split and the filters)",
                             field="--bvh")
    key = _cache_key(_file_list_meta(clips))
    if cache.exists():
        try:
            data = TrainingData.load(cache)
            if data.meta.get("key") == key:
                log(f"using cache {cache} ({data.num_clips} clips, {data.num_frames} frames)")
                return data
        except InputFileError:
            pass
        log(f"cache {cache} is stale; rebuilding")
    log(f"preprocessing {len(clips)} BVH clips into {cache}")
    build_cache(clips, cache, log=log)
    data = TrainingData.load(cache)
    log(f"cache ready: {data.num_clips} clips, {data.num_frames} frames"
        + (f", {len(data.meta['skipped'])} skipped" if data.meta.get("skipped") else ""))
    return data


# --------------------------------------------------------------------------------------------
# Windows
# --------------------------------------------------------------------------------------------


def _mirror_quats(q: np.ndarray) -> np.ndarray:
    """Left/right mirror of (..., 21, 4) local rotations: swap mirrored joints and conjugate by
    diag(-1, 1, 1) (body x = left): (w, x, y, z) -> (w, x, -y, -z)."""
    q = q[..., _MIRROR_LOCAL, :].copy()
    q[..., 2:] *= -1.0
    return q


def _mirror_T(T: np.ndarray) -> np.ndarray:
    """Mirror (..., 7) world poses by the world plane x = 0 (frames with x = left/right axis):
    R -> M R M, M = diag(-1, 1, 1); p -> M p."""
    T = T.copy()
    T[..., 2:4] *= -1.0          # qy, qz
    T[..., 4] *= -1.0            # tx
    return T


class WindowSampler:
    """Random training windows from `TrainingData` (module docstring). Its random state lives in
    a numpy Generator (`rng`), so `state()` / `set_state()` make resumption exact."""

    def __init__(self, data: TrainingData, cfg, *, window: int = 128, mirror_prob: float = 0.5,
                 yaw_augment: bool = True, seed: int = 0) -> None:
        self.data = data
        self.cfg = cfg
        self.window = int(window)
        self.mirror_prob = float(mirror_prob)
        self.yaw_augment = bool(yaw_augment)
        self.rng = np.random.default_rng(seed)
        self._p = data.clip_len / data.clip_len.sum()

    def state(self) -> dict:
        """JSON-safe state of the random generator."""
        return self.rng.bit_generator.state

    def set_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state

    def sample_indices(self, batch: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frame indices (B, W) into the cached arrays, mask (B, W), clip ids (B,))."""
        d, W, rng = self.data, self.window, self.rng
        clip = rng.choice(d.num_clips, size=batch, p=self._p)
        n = d.clip_len[clip]
        start = (rng.random(batch) * np.maximum(n - W + 1, 1)).astype(np.int64)
        offs = np.arange(W)[None, :]
        mask = offs < (n - start)[:, None]
        local = np.minimum(start[:, None] + offs, (n - 1)[:, None])
        return d.clip_start[clip][:, None] + local, mask, clip

    def sample(self, batch: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(x0 (B, W, x_dim), cond (B, W, 22), mask (B, W) bool), float32."""
        d, rng = self.data, self.rng
        idx, mask, clip = self.sample_indices(batch)
        q = d.quats_local[idx].astype(np.float64)                 # (B, W, 21, 4)
        T = d.T_world_cpf[idx].copy()                             # (B, W, 7)
        c = d.contacts[idx].astype(np.float32)                    # (B, W, 21)
        mirror = rng.random(batch) < self.mirror_prob
        yaw = rng.uniform(-np.pi, np.pi, batch) if self.yaw_augment else np.zeros(batch)
        if mirror.any():
            q[mirror] = _mirror_quats(q[mirror])
            T[mirror] = _mirror_T(T[mirror])
            c[mirror] = c[mirror][..., _MIRROR_LOCAL]
        # world yaw about Z and centring on the window's first frame (the conditioning is
        # invariant to both; centring keeps float32 exact)
        T[..., 4:6] -= T[:, :1, 4:6]
        cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
        qz = np.stack([cy, np.zeros_like(cy), np.zeros_like(cy), sy], -1)[:, None, :]
        T[..., :4] = quat_multiply(qz, T[..., :4])
        x, y = T[..., 4].copy(), T[..., 5].copy()
        T[..., 4] = np.cos(yaw)[:, None] * x - np.sin(yaw)[:, None] * y
        T[..., 5] = np.sin(yaw)[:, None] * x + np.cos(yaw)[:, None] * y
        R_local = quat_to_matrix_t(torch.from_numpy(q.astype(np.float32)))
        Tt = torch.from_numpy(T.astype(np.float32))
        cond = cpf_conditioning(Tt, torch.from_numpy(d.floor_z[clip].astype(np.float32)))
        betas = torch.zeros(batch, 1, 16)
        x0 = pack_x(betas, R_local, torch.from_numpy(c), self.cfg)
        return x0, cond, torch.from_numpy(mask)
