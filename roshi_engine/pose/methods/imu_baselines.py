"""The two IMU baselines of the paper's results table: "imu-naive" and "imu-root".

Both take the nine tracked bones straight from the IMUs (`PoseInputs.R_world_B`: pelvis 0,
shoulders 16/17 (upper arms), elbows 18/19 (forearms), hips 1/2 (thighs), knees 4/5 (shins)) and
the root rotation from the pelvis bone. A tracked bone missing at a frame (a gap of that tracker)
follows its parent (identity local rotation) there.

imu-naive (the paper's IMU-only baseline, "naive head-to-root"):
- untracked joints (spine1-3, neck, head, collars, wrists, ankles, feet) are canonical: identity
  local rotation, i.e. they follow their parent;
- root position = head (CPF) position minus a FIXED world-vertical offset: the skeleton's
  rest-pose height of the CPF above the pelvis joint (pelvis directly below the CPF).

imu-root ("IMU + EgoAllo root"):
- spine1, spine2, spine3, neck and head share the pelvis->head rotation
  `R_rel = R_world_pelvis^T R_world_head` (head joint orientation from the CPF,
  `R_world_head = R_world_cpf R_head_cpf^T`): local rotation of chain joint i =
  `exp(w_i log R_rel)` with weights `spine_weights` (default 0.15, 0.15, 0.15, 0.30, 0.25: the
  lumbar/thoracic spine bends less than the neck turns), which multiply to exactly `R_rel`;
  collars, wrists, ankles and feet are canonical as in imu-naive;
- root position: `root_source` "chain" = `body.fk.root_from_cpf` (the root such that forward
  kinematics through that spine chain puts the CPF exactly on the head trajectory);
  "egoallo" = the root translation of the EgoAllo head-only diffusion
  (`pose.methods.diffusion.egoallo_root(inputs, config) -> (T, 7)`) with the pelvis IMU's
  rotation. Default: "egoallo" when that function is available, else "chain"; the provenance
  records which was used (`root_source`) and why (`root_source_note`).

Frames where the head or the pelvis bone is invalid are marked invalid and hold the nearest
valid frame's pose (so every array stays finite).

Contacts (both): for the ankles (7, 8) and feet (10, 11), `foot_contacts`: soft probability
`sigmoid((h_rest + 0.05 m − h) / 0.015 m) · sigmoid((0.3 m/s − v) / 0.08 m/s)` of the joint's
height h above the floor (h_rest = its rest-pose height with the feet flat) and speed v
(central differences); 0 for the other joints and invalid frames.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from roshi_engine.body.skeleton import Skeleton, rest_joints
from roshi_engine.body.topology import (HEAD, LEFT_ANKLE, LEFT_FOOT, NECK, NUM_JOINTS, PARENTS,
                                        RIGHT_ANKLE, RIGHT_FOOT, SPINE1, SPINE2, SPINE3)
from roshi_engine.errors import RoshiError
from roshi_engine.geometry.so3 import quat_to_matrix, so3_exp, so3_log
from roshi_engine.pose.inputs import SEGMENT_JOINTS, PoseInputs
from roshi_engine.pose.methods import MethodConfig
from roshi_engine.pose.result import PoseResult, base_provenance, make_pose_result

__all__ = [
    "SPINE_CHAIN",
    "DEFAULT_SPINE_WEIGHTS",
    "CONTACT_JOINTS",
    "naive_root_offset_m",
    "foot_contacts",
    "spine_locals",
    "run_imu_naive",
    "run_imu_root",
    "METHODS",
]

SPINE_CHAIN: tuple[int, ...] = (SPINE1, SPINE2, SPINE3, NECK, HEAD)
"""Joints between the pelvis and the head (3, 6, 9, 12, 15)."""
DEFAULT_SPINE_WEIGHTS: tuple[float, ...] = (0.15, 0.15, 0.15, 0.30, 0.25)
"""Share of the pelvis->head rotation each `SPINE_CHAIN` joint carries in imu-root (sum 1)."""
CONTACT_JOINTS: tuple[int, ...] = (LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT)
"""Joints that get a contact probability (7, 8, 10, 11)."""

_CONTACT_DEFAULTS = {"contact_height_margin_m": 0.05, "contact_height_scale_m": 0.015,
                     "contact_speed_mps": 0.3, "contact_speed_scale_mps": 0.08}


# --------------------------------------------------------------------------------------------
# shared pieces


def naive_root_offset_m(skeleton: Skeleton) -> float:
    """Rest-pose height (m) of the CPF above the pelvis joint (imu-naive's fixed offset)."""
    P = rest_joints(skeleton)
    return float(P[HEAD, 1] + skeleton.T_head_cpf[5])


def foot_contacts(joints_world: np.ndarray, floor_z: float, rate_hz: float, skeleton: Skeleton,
                  valid: np.ndarray | None = None, *, height_margin_m: float = 0.05,
                  height_scale_m: float = 0.015, speed_mps: float = 0.3,
                  speed_scale_mps: float = 0.08) -> np.ndarray:
    """(T, 21) float32 contact probabilities of joints 1..21 from (T, 22, 3) joint positions
    (world, Z up): non-zero only for `CONTACT_JOINTS` (module docstring; the formula of
    `pose.contacts.estimate_foot_contacts`), 0 where not `valid`."""
    from roshi_engine.pose.contacts import (ContactConfig, estimate_foot_contacts,
                                            foot_rest_heights_m)
    cfg = ContactConfig(height_margin_m=height_margin_m, height_scale_m=height_scale_m,
                        speed_max_mps=speed_mps, speed_scale_mps=speed_scale_mps)
    out = estimate_foot_contacts(joints_world, floor_z, rate_hz, foot_rest_heights_m(skeleton),
                                 cfg)
    if valid is not None:
        out[~np.asarray(valid, bool)] = 0.0
    return out


def _nearest_valid(valid: np.ndarray) -> np.ndarray:
    """(T,) index of the nearest valid frame (ties to the earlier)."""
    idx = np.flatnonzero(valid)
    T = valid.shape[0]
    pos = np.searchsorted(idx, np.arange(T))
    lo = idx[np.clip(pos - 1, 0, idx.size - 1)]
    hi = idx[np.clip(pos, 0, idx.size - 1)]
    t = np.arange(T)
    return np.where(np.abs(t - lo) <= np.abs(hi - t), lo, hi)


def _check_params(method: str, params: dict[str, Any], known: dict[str, Any]) -> dict[str, Any]:
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise RoshiError(f"unknown parameter(s) {', '.join(unknown)} for pose method {method}; "
                         f"known: {', '.join(sorted(known))}", field="params")
    return {**known, **params}


def _globals(inputs: PoseInputs, R_local_default: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 22, 3, 3) global rotations: the pelvis and tracked bones from the IMUs (where valid),
    every other joint its parent's rotation times `R_local_default[:, j-1]`; and (T, 9) the
    tracked bones that were used."""
    T = len(inputs)
    eye = np.broadcast_to(np.eye(3), (T, 3, 3))
    R_trk = np.where(inputs.bone_valid[..., None, None], inputs.R_world_B, eye[:, None])
    G = np.empty((T, NUM_JOINTS, 3, 3))
    G[:, 0] = R_trk[:, 0]
    slot = {j: k for k, j in enumerate(SEGMENT_JOINTS)}
    for j in range(1, NUM_JOINTS):
        follow = G[:, PARENTS[j]] @ R_local_default[:, j - 1]
        if j in slot:
            k = slot[j]
            G[:, j] = np.where(inputs.bone_valid[:, k, None, None], R_trk[:, k], follow)
        else:
            G[:, j] = follow
    return G, inputs.bone_valid


def _frames(inputs: PoseInputs) -> np.ndarray:
    valid = inputs.head_valid & inputs.bone_valid[:, 0]
    if not valid.any():
        raise RoshiError("no frame has both a head pose and a pelvis bone orientation",
                         path=inputs.session_dir or None,
                         hint="check the head trajectory and the pelvis tracker overlap")
    return valid


def _finish(inputs: PoseInputs, config: MethodConfig, method: str, params: dict[str, Any],
            G: np.ndarray, t_root: np.ndarray, valid: np.ndarray,
            extra: dict[str, Any]) -> PoseResult:
    from roshi_engine.body.fk import global_to_local
    src = _nearest_valid(valid)
    G = G[src]
    t_root = t_root[src]
    R_root, R_local = global_to_local(G)
    config.report(0.7, "forward kinematics")
    prov = base_provenance(inputs, method, config, params=params)
    prov.update(extra)
    prov["config_identity"] = config.identity()
    prov["tracked_bone_fraction"] = float(inputs.bone_valid[valid].mean()) if valid.any() else 0.0
    res = make_pose_result(inputs, method=method, R_world_root=R_root, t_world_root=t_root,
                           R_local=R_local, valid=valid,
                           contacts=np.zeros((len(inputs), NUM_JOINTS - 1), np.float32),
                           provenance=prov)
    contacts = foot_contacts(res.joints_world, inputs.floor_z, inputs.rate_hz, inputs.skeleton,
                             valid, height_margin_m=params["contact_height_margin_m"],
                             height_scale_m=params["contact_height_scale_m"],
                             speed_mps=params["contact_speed_mps"],
                             speed_scale_mps=params["contact_speed_scale_mps"])
    config.report(1.0, "done")
    return PoseResult(t_ns=res.t_ns, body_quats=res.body_quats, T_world_root=res.T_world_root,
                      joints_world=res.joints_world, contacts=contacts, valid=res.valid,
                      skeleton=res.skeleton, method=method, provenance=res.provenance)


# --------------------------------------------------------------------------------------------
# the methods


def run_imu_naive(inputs: PoseInputs, config: MethodConfig | None = None) -> PoseResult:
    """The IMU-only baseline (module docstring)."""
    config = config or MethodConfig()
    params = _check_params("imu-naive", dict(config.params), dict(_CONTACT_DEFAULTS))
    config.report(0.0, "bones")
    valid = _frames(inputs)
    T = len(inputs)
    G, _ = _globals(inputs, np.broadcast_to(np.eye(3), (T, NUM_JOINTS - 1, 3, 3)))
    config.check_cancel()
    d = naive_root_offset_m(inputs.skeleton)
    t_root = np.asarray(inputs.T_world_cpf[:, 4:], np.float64) - np.array([0.0, 0.0, d])
    return _finish(inputs, config, "imu-naive", params, G, t_root, valid,
                   {"root_source": "fixed_offset", "root_offset_m": d})


def _egoallo_root_fn() -> Any | None:
    try:
        from roshi_engine.pose.methods import diffusion  # type: ignore[attr-defined]
    except ImportError:
        return None
    fn = getattr(diffusion, "egoallo_root", None)
    return fn if callable(fn) else None


def spine_locals(R_world_pelvis: np.ndarray, R_world_head: np.ndarray,
                 weights: tuple[float, ...] = DEFAULT_SPINE_WEIGHTS) -> np.ndarray:
    """(T, 5, 3, 3) local rotations of `SPINE_CHAIN` that carry the pelvis (T, 3, 3) to the
    head joint orientation (T, 3, 3): `exp(w_i log(R_pelvis^T R_head))`."""
    w = np.asarray(weights, np.float64)
    rel = so3_log(np.swapaxes(R_world_pelvis, -1, -2) @ R_world_head)  # (T, 3)
    return so3_exp(rel[:, None, :] * w[None, :, None])


def run_imu_root(inputs: PoseInputs, config: MethodConfig | None = None) -> PoseResult:
    """IMU bones + a root from the head trajectory (module docstring)."""
    from roshi_engine.body.fk import root_from_cpf
    config = config or MethodConfig()
    known = {**_CONTACT_DEFAULTS, "root_source": None,
             "spine_weights": list(DEFAULT_SPINE_WEIGHTS)}
    params = _check_params("imu-root", dict(config.params), known)
    w = np.asarray(params["spine_weights"], np.float64)
    if w.shape != (len(SPINE_CHAIN),) or not np.all(np.isfinite(w)) or not np.isclose(w.sum(), 1):
        raise RoshiError(f"must be {len(SPINE_CHAIN)} numbers summing to 1, not "
                         f"{params['spine_weights']!r}", field="params.spine_weights")
    requested = params["root_source"]
    if requested not in (None, "egoallo", "chain"):
        raise RoshiError(f"unknown root_source {requested!r}; use egoallo or chain",
                         field="params.root_source")
    config.report(0.0, "bones")
    valid = _frames(inputs)
    T = len(inputs)
    # spine chain from the pelvis bone to the head joint orientation
    R_pel = np.where(inputs.bone_valid[:, 0, None, None], inputs.R_world_B[:, 0], np.eye(3))
    Tc = np.where(inputs.head_valid[:, None], inputs.T_world_cpf, [1.0, 0, 0, 0, 0, 0, 0])
    R_head_cpf = quat_to_matrix(np.asarray(inputs.skeleton.T_head_cpf[:4], np.float64))
    R_world_head = quat_to_matrix(Tc[:, :4]) @ R_head_cpf.T
    L = np.broadcast_to(np.eye(3), (T, NUM_JOINTS - 1, 3, 3)).copy()
    L[:, [j - 1 for j in SPINE_CHAIN]] = spine_locals(R_pel, R_world_head, tuple(w))
    G, _ = _globals(inputs, L)
    config.check_cancel()
    config.report(0.3, "root")

    note = ""
    fn = _egoallo_root_fn() if requested in (None, "egoallo") else None
    if requested == "egoallo" and fn is None:
        raise RoshiError("root_source egoallo needs the egoallo method "
                         "(roshi_engine.pose.methods.diffusion.egoallo_root), which is not "
                         "available", field="params.root_source", hint="use root_source=chain")
    source = "chain"
    t_root = None
    if fn is not None:
        try:
            T_root = np.asarray(fn(inputs, replace(config, params={})), np.float64)
            if T_root.shape != (T, 7):
                raise ValueError(f"egoallo_root returned shape {T_root.shape}, not {(T, 7)}")
            t_root = T_root[:, 4:]
            source = "egoallo"
        except RoshiError as e:
            if requested == "egoallo":
                raise
            note = f"egoallo root unavailable ({e}); used the chain"
    elif requested is None:
        note = "egoallo method not available; used the chain"
    if t_root is None:
        from roshi_engine.body.fk import global_to_local
        _, R_local = global_to_local(G)
        T_root = root_from_cpf(Tc, R_local, inputs.skeleton)
        t_root = T_root[:, 4:]
    params = {**params, "root_source": requested}
    return _finish(inputs, config, "imu-root", params, G, np.asarray(t_root), valid,
                   {"root_source": source, "root_source_note": note})


METHODS = {"imu-naive": run_imu_naive, "imu-root": run_imu_root}
"""Method name -> entry point (the registry's lookup table for this module)."""
