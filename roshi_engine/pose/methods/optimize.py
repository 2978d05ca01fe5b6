"""roshi-opt: the pose as a test-time optimisation, no learned prior.

Over windows of frames, the body's joint rotations are fitted to the head (CPF) trajectory and the
nine IMU bone orientations, with joint-limit, smoothness and foot-contact terms, by L-BFGS (torch,
CPU or CUDA).

Variables, per frame t of a window:
- `v[t, k]` (17, 3): rotation vectors of the local rotations of the joints that move something
  the objective sees (`ACTIVE_JOINTS`: every joint but the feet 10/11 and wrists 20/21, whose
  rotations stay at the initialisation, i.e. the rest pose), `R_local = exp(v)` (local
  rotations stay far from 180°, where this chart is singular);
- `w[t]` (3,): the root rotation as a correction of its start value, `R_world_root = R0 exp(w)`;
- `d[t]` (3,): the head position residual. The root translation follows from the head:
  `t_world_root = p_world_cpf_target - p_cpf(R) + d`, where `p_cpf(R)` is the CPF position by
  forward kinematics with the root at the origin, so the FK CPF sits at `target + d`. Rotations
  and translation are decoupled (turning the spine does not drag the head away) and the head
  position term is simply `|d|^2`. Where the head is invalid the target is interpolated (linear
  across a gap, held at the ends) and carries no weight.

Initialisation (the "IMU baseline", `initial_state`): the pelvis and the eight limb bones from
`inputs.R_world_B` (a tracker's gaps bridged by slerp of its local rotation between the valid
frames around them; a tracker never valid stays at its parent's orientation; a pelvis never valid
faces the head's heading, upright); spine1, spine2, spine3, neck and head slerped from the pelvis
orientation to the head joint's (`R_world_head = R_world_cpf R_head_cpf^T`) in the shares of
imu-root (`imu_baselines.DEFAULT_SPINE_WEIGHTS` 0.15, 0.15, 0.15, 0.30, 0.25, cumulated);
collars, wrists, ankles and feet follow their parents; the root translation through FK from the
CPF. Warm start (`warm_start`): that initialisation smoothed in time by the quadratic problem of
the imu/smooth_rot (rotation vectors of the local rotations, the root quaternion) and
head_pos/smooth_root (root translation) terms alone, one pentadiagonal solve per channel with
two Huber reweightings; L-BFGS starts there, which saves most of its iterations.

Objective = sum of weighted terms, each summed over joints and averaged over frames:
- head_pos: huber(|d|) on head-valid frames (m^2);
- head_rot: huber(||R_cpf - R_cpf_target||_F / sqrt 2) (that norm is 2 sin(angle / 2) ~ angle;
  rad^2);
- imu: the same for the nine tracked bones' R_world_B against `inputs.R_world_B` where
  `bone_valid` (rad^2 per bone);
- limits: squared violations of the swing-twist joint limits (`pose.joint_limits.LimitPenalty`,
  in 2 tan(angle / 2) units, ~rad^2);
- smooth_rot: squared second differences of the local and root rotation matrices times fps^4 / 2
  (~ angular acceleration squared, (rad/s^2)^2);
- smooth_root: squared root acceleration ((m/s^2)^2);
- skate: contact-weighted squared velocity of the ankles and feet (weight c(t) c(t+1), (m/s)^2);
- floor: squared depth of each foot joint below `floor_z + floor_clearance_fraction * h_rest`
  (h_rest: its standing height above the floor; m^2);
- neutral: squared rotation vectors of the untracked active joints (spine, neck, head, collars,
  ankles): a weak pull to the rest pose; along the spine chain each joint's weight is inversely
  proportional to its share above, so the chain splits the pelvis->head rotation in those shares.
huber(r) = r^2 for r <= delta, 2 delta r - delta^2 beyond.

Solver: `contact_passes` rounds per window batch; each first estimates the foot contacts from
the current solution (`pose.contacts`: height above the floor and speed), then runs
`iterations` L-BFGS iterations (strong Wolfe line search); up to `extra_passes` more rounds
follow while a foot joint is still more than `floor_tolerance_m` below its floor clearance.
L-BFGS optimises, besides the per-frame variables, coarse copies of them on knots every 4, 16
and 64 frames (linear interpolation between knots, added to the per-frame values;
`multiresolution`): the same solutions, but slow corrections that span many frames (lifting a
foot out of the floor for a second, bending a spine) take a few iterations instead of hundreds,
which the smoothness terms would otherwise impose. The output contacts are estimated from the
final joints.

Windows: `window_frames` frames with `overlap_frames` overlap (the last window ends at the end of
the take); `windows_per_batch` windows are solved together as one batch (independent problems,
one L-BFGS), so the solver's memory is bounded by one batch whatever the take length. Window
solutions are blended with ramps over the overlaps (normalised quaternion averages).

Defaults (`RoshiOptParams`; `MethodConfig.params` overrides them by name) were tuned on the
synthetic takes of `pose.synthetic` and on mocap clips with simulated sensors
(`bench/pose_opt_speed.py --mocap`; 3° IMU noise, 5 mm / 1° head noise).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Callable

import numpy as np
import torch

from roshi_engine.body.fk import fk_numpy, global_to_local
from roshi_engine.body.topology import HEAD, NECK, NUM_JOINTS, PARENTS, SPINE1, SPINE2, SPINE3
from roshi_engine.errors import RoshiError
from roshi_engine.geometry.so3 import matrix_to_quat, quat_slerp, quat_to_matrix, so3_log
from roshi_engine.geometry.so3 import so3_exp as so3_exp_np
from roshi_engine.pose.contacts import (FOOT_JOINTS, ContactConfig, estimate_foot_contacts,
                                        foot_contact_probabilities, foot_rest_heights_m)
from roshi_engine.pose.inputs import SEGMENT_JOINTS, PoseInputs
from roshi_engine.pose.joint_limits import LimitPenalty
from roshi_engine.pose.methods import MethodConfig
from roshi_engine.pose.methods.imu_baselines import DEFAULT_SPINE_WEIGHTS
from roshi_engine.pose.result import PoseResult, base_provenance, make_pose_result

__all__ = [
    "METHOD",
    "TERMS",
    "ACTIVE_JOINTS",
    "RoshiOptParams",
    "OptState",
    "initial_state",
    "warm_start",
    "smooth_channels",
    "window_spans",
    "active_fk",
    "solve",
    "evaluate_terms",
    "run_roshi_opt",
]

METHOD = "roshi-opt"
TERMS: tuple[str, ...] = ("head_pos", "head_rot", "imu", "limits", "smooth_rot", "smooth_root",
                          "skate", "floor", "neutral")
"""The objective's terms (each has a weight `w_<term>`)."""

ACTIVE_JOINTS: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19)
"""Joints whose local rotations are optimised, ordered by tree level so that each level's parents
are a contiguous block of the previous one (`active_fk`)."""
_ACTIVE_LOCAL = [j - 1 for j in ACTIVE_JOINTS]
_IMU_FK_ORDER = (0, 1, 2, 4, 5, 16, 17, 18, 19)          # tracked joints as `active_fk` gives them
_IMU_PERM = [SEGMENT_JOINTS.index(j) for j in _IMU_FK_ORDER]  # SEGMENTS index of each
_SPINE_CHAIN = (SPINE1, SPINE2, SPINE3, NECK, HEAD)
_SPINE_SHARE = dict(zip(_SPINE_CHAIN, DEFAULT_SPINE_WEIGHTS))
# neutral-term weight per active joint: 0 for tracked joints; along the spine chain inversely
# proportional to the joint's share of the pelvis->head rotation (the minimum of the weighted
# squares then splits a rotation in those shares); 1 elsewhere (collars, ankles)
_NEUTRAL = np.array([0.0 if j in SEGMENT_JOINTS else
                     (1.0 / len(_SPINE_CHAIN)) / _SPINE_SHARE[j] if j in _SPINE_SHARE else 1.0
                     for j in ACTIVE_JOINTS])
_COARSE_SPACINGS = (4, 16, 64)
_R_W_C0 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # body rest -> facing +X


@dataclass(frozen=True)
class RoshiOptParams:
    """Weights and solver settings of roshi-opt (`MethodConfig.params` overrides by name)."""

    w_head_pos: float = 4.0e4
    """Head position, per m^2 (1 / (5 mm)^2)."""
    w_head_rot: float = 1.0e3
    """Head orientation, per rad^2 (~1 / (1.8°)^2)."""
    w_imu: float = 3.0e2
    """IMU bone orientations, per rad^2 and bone (~1 / (3.3°)^2)."""
    w_limits: float = 1.0e4
    """Joint-limit violations, per rad^2."""
    w_smooth_rot: float = 2.0e-3
    """Angular accelerations of the local and root rotations, per (rad/s^2)^2."""
    w_smooth_root: float = 2.0e-2
    """Root acceleration, per (m/s^2)^2."""
    w_skate: float = 2.0e2
    """Contact-weighted foot velocity, per (m/s)^2 and foot joint."""
    w_floor: float = 1.0e4
    """Foot joints below the floor clearance, per m^2."""
    w_neutral: float = 1.0
    """Untracked joints away from the rest pose, per rad^2 and joint."""
    huber_head_pos_m: float = 0.05
    """Huber threshold of the head position residual (m)."""
    huber_head_rot_deg: float = 10.0
    """Huber threshold of the head orientation residual (degrees)."""
    huber_imu_deg: float = 10.0
    """Huber threshold of the IMU bone residuals (degrees; larger ones count linearly)."""
    floor_clearance_fraction: float = 0.6
    """A foot joint must stay this fraction of its standing height above the floor."""
    contact_height_margin_m: float = 0.05
    """Contact estimate: height above the standing height at which p = 0.5 (m)."""
    contact_height_scale_m: float = 0.015
    """Contact estimate: width of the height ramp (m)."""
    contact_speed_mps: float = 0.3
    """Contact estimate: speed at which p = 0.5 (m/s)."""
    contact_speed_scale_mps: float = 0.08
    """Contact estimate: width of the speed ramp (m/s)."""
    window_frames: int = 256
    """Frames per window."""
    overlap_frames: int = 32
    """Frames shared by consecutive windows (blended)."""
    windows_per_batch: int = 8
    """Windows solved together in one batch."""
    iterations: int = 15
    """L-BFGS iterations per contact pass."""
    contact_passes: int = 2
    """Rounds of (estimate contacts, optimise)."""
    extra_passes: int = 2
    """Further rounds for a batch whose feet are still more than `floor_tolerance_m` below their
    floor clearance."""
    floor_tolerance_m: float = 0.01
    """Depth below the floor clearance (m) that triggers an extra round."""
    lbfgs_history: int = 20
    """L-BFGS memory."""
    multiresolution: bool = True
    """Add coarse copies of the variables (linear interpolation between knots every 4, 16 and 64
    frames) that L-BFGS optimises together with the per-frame ones: a preconditioner for slow,
    smooth corrections (the result is still one value per frame)."""
    warm_start: bool = True
    """Start L-BFGS from the smoothed initialisation (else from the initialisation itself)."""
    dtype: str = "float32"
    """Torch dtype of the optimisation: float32 or float64."""
    cpu_threads: int = 1
    """Torch CPU threads while solving on the CPU (the previous setting is restored afterwards;
    0 = leave torch's setting). The tensors are small: more threads mostly add overhead (a 5-min
    take took 7 times longer with 2 threads than with 1 on a busy 2-core machine)."""

    @classmethod
    def from_params(cls, params: dict[str, Any] | None) -> RoshiOptParams:
        """The defaults updated with `params`; unknown names or bad values raise RoshiError."""
        params = dict(params or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(params) - names)
        if unknown:
            raise RoshiError(f"unknown parameter(s) {', '.join(unknown)} for pose method "
                             f"{METHOD}; known: {', '.join(sorted(names))}", field="params")
        defaults = cls()
        out: dict[str, Any] = {}
        for k, v in params.items():
            kind = type(getattr(defaults, k))
            try:
                if kind is bool:
                    if not isinstance(v, bool):
                        raise ValueError
                    out[k] = v
                elif kind is int:
                    if isinstance(v, bool) or float(v) != int(float(v)):
                        raise ValueError
                    out[k] = int(float(v))
                elif kind is float:
                    if isinstance(v, bool):
                        raise ValueError
                    out[k] = float(v)
                else:
                    out[k] = str(v)
            except (TypeError, ValueError):
                raise RoshiError(f"must be a {kind.__name__}, not {v!r}",
                                 field=f"params.{k}") from None
        p = replace(defaults, **out)
        p.check()
        return p

    def check(self) -> None:
        """Raise RoshiError for values the solver cannot use."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if not math.isfinite(v) or v < 0:
                    raise RoshiError(f"must be a finite number >= 0, not {v!r}",
                                     field=f"params.{f.name}")
        if self.window_frames < 8:
            raise RoshiError("must be at least 8", field="params.window_frames")
        if self.overlap_frames > self.window_frames // 2:
            raise RoshiError("must be at most window_frames / 2", field="params.overlap_frames")
        for name in ("windows_per_batch", "contact_passes", "lbfgs_history"):
            if getattr(self, name) < 1:
                raise RoshiError("must be at least 1", field=f"params.{name}")
        for name in ("huber_head_pos_m", "huber_head_rot_deg", "huber_imu_deg"):
            if getattr(self, name) <= 0:
                raise RoshiError("must be > 0", field=f"params.{name}")
        if self.huber_head_rot_deg >= 180 or self.huber_imu_deg >= 180:
            raise RoshiError("Huber thresholds on angles must be below 180°", field="params")
        if self.dtype not in ("float32", "float64"):
            raise RoshiError(f"must be float32 or float64, not {self.dtype!r}",
                             field="params.dtype")

    def weights(self) -> dict[str, float]:
        """Term name -> weight."""
        return {t: float(getattr(self, "w_" + t)) for t in TERMS}

    def contact_config(self) -> ContactConfig:
        """The contact-estimate thresholds."""
        return ContactConfig(height_margin_m=self.contact_height_margin_m,
                             height_scale_m=self.contact_height_scale_m,
                             speed_max_mps=self.contact_speed_mps,
                             speed_scale_mps=self.contact_speed_scale_mps)


@dataclass(frozen=True)
class OptState:
    """A body motion on T frames (numpy float64)."""

    R_world_root: np.ndarray
    """(T, 3, 3) pelvis orientation."""
    R_local: np.ndarray
    """(T, 21, 3, 3) local rotations of joints 1..21."""
    t_world_root: np.ndarray
    """(T, 3) pelvis position (m)."""

    def joints(self, offsets_m: np.ndarray) -> np.ndarray:
        """(T, 22, 3) joint positions by forward kinematics."""
        return fk_numpy(self.R_world_root, self.t_world_root, self.R_local, offsets_m)[0]


# --------------------------------------------------------------------------------------------
# the take's targets and the initialisation


def _fill_quat_gaps(q: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, 4) wxyz with rows where `valid` is False bridged by slerp between the valid rows around
    them (held before the first and after the last); `valid` must have a True."""
    T = q.shape[0]
    idx = np.flatnonzero(valid)
    out = q.copy()
    if idx.size == T:
        return out
    i = np.arange(T)
    pos = np.searchsorted(idx, i)
    prv = idx[np.clip(pos - 1, 0, idx.size - 1)]
    nxt = idx[np.clip(pos, 0, idx.size - 1)]
    lo = np.where(prv <= i, prv, nxt)
    hi = np.where(nxt >= i, nxt, prv)
    u = np.clip((i - lo) / np.maximum(hi - lo, 1), 0.0, 1.0)
    gap = ~valid
    out[gap] = quat_slerp(q[lo[gap]], q[hi[gap]], u[gap])
    return out


def _fill_vec_gaps(x: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, n) with rows where `valid` is False interpolated linearly (held at the ends)."""
    idx = np.flatnonzero(valid)
    i = np.arange(x.shape[0])
    return np.stack([np.interp(i, idx, x[idx, c]) for c in range(x.shape[1])], axis=1)


@dataclass
class _Take:
    """Whole-take targets (numpy float64)."""

    R_cpf: np.ndarray    # (T, 3, 3) head targets, gaps filled
    p_cpf: np.ndarray    # (T, 3)
    head_w: np.ndarray   # (T,) 1 where the head is valid
    R_imu: np.ndarray    # (T, 9, 3, 3) in SEGMENTS order, identity where invalid
    imu_w: np.ndarray    # (T, 9) 1 where the bone is valid


def _targets(inputs: PoseInputs) -> _Take:
    T_cpf = np.asarray(inputs.T_world_cpf, np.float64)
    hv = np.asarray(inputs.head_valid, bool) & np.all(np.isfinite(T_cpf), axis=1)
    if not hv.any():
        raise RoshiError("roshi-opt needs a head trajectory, but no frame has a valid head pose",
                         path=inputs.session_dir or None,
                         hint="import Aria/MPS data that overlaps the IMU recording")
    Tc = np.where(hv[:, None], T_cpf, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    q = Tc[:, :4] / np.linalg.norm(Tc[:, :4], axis=1, keepdims=True)
    R_B = np.asarray(inputs.R_world_B, np.float64)
    bv = np.asarray(inputs.bone_valid, bool) & np.all(np.isfinite(R_B), axis=(2, 3))
    return _Take(R_cpf=quat_to_matrix(_fill_quat_gaps(q, hv)), p_cpf=_fill_vec_gaps(Tc[:, 4:], hv),
                 head_w=hv.astype(np.float64),
                 R_imu=np.where(bv[..., None, None], R_B, np.eye(3)), imu_w=bv.astype(np.float64))


def _root_from_head(take: _Take, R_root: np.ndarray, R_local: np.ndarray, skeleton: Any
                    ) -> np.ndarray:
    """(T, 3) root positions that put the FK CPF on the head targets."""
    J0, G0 = fk_numpy(R_root, np.zeros(R_root.shape[:-2] + (3,)), R_local, skeleton.offsets_m)
    p_rel = J0[:, HEAD] + np.einsum("tij,j->ti", G0[:, HEAD], np.asarray(skeleton.T_head_cpf[4:]))
    return take.p_cpf - p_rel


def _initial_state(inputs: PoseInputs, take: _Take) -> OptState:
    T = len(inputs)
    sk = inputs.skeleton
    R_head = take.R_cpf @ quat_to_matrix(np.asarray(sk.T_head_cpf[:4], np.float64)).T
    bv = take.imu_w > 0
    G = np.empty((T, NUM_JOINTS, 3, 3))
    if bv[:, 0].any():
        G[:, 0] = quat_to_matrix(_fill_quat_gaps(matrix_to_quat(take.R_imu[:, 0]), bv[:, 0]))
    else:  # upright, facing where the head faces
        fwd = R_head[:, :, 2]
        yaw = np.arctan2(fwd[:, 1], fwd[:, 0])
        Rz = np.zeros((T, 3, 3))
        Rz[:, 0, 0], Rz[:, 0, 1] = np.cos(yaw), -np.sin(yaw)
        Rz[:, 1, 0], Rz[:, 1, 1] = np.sin(yaw), np.cos(yaw)
        Rz[:, 2, 2] = 1.0
        G[:, 0] = Rz @ _R_W_C0
    q0, qh = matrix_to_quat(G[:, 0]), matrix_to_quat(R_head)
    for j, u in zip(_SPINE_CHAIN, np.cumsum(DEFAULT_SPINE_WEIGHTS)):
        G[:, j] = quat_to_matrix(quat_slerp(q0, qh, np.full(T, min(1.0, float(u)))))
    slot = {j: k for k, j in enumerate(SEGMENT_JOINTS)}
    for j in range(1, NUM_JOINTS):
        if j in _SPINE_CHAIN:
            continue
        parent = G[:, PARENTS[j]]
        k = slot.get(j)
        if k is not None and bv[:, k].any():
            q_loc = matrix_to_quat(np.swapaxes(parent, -1, -2) @ take.R_imu[:, k])
            G[:, j] = parent @ quat_to_matrix(_fill_quat_gaps(q_loc, bv[:, k]))
        else:
            G[:, j] = parent
    R_root, R_local = global_to_local(G)
    return OptState(R_world_root=R_root, R_local=R_local,
                    t_world_root=_root_from_head(take, R_root, R_local, sk))


def initial_state(inputs: PoseInputs) -> OptState:
    """The IMU-baseline initialisation (module docstring)."""
    return _initial_state(inputs, _targets(inputs))


# --------------------------------------------------------------------------------------------
# warm start: per-channel quadratic smoothing (pentadiagonal solves), Huber by reweighting


def smooth_channels(y: np.ndarray, lam: np.ndarray, mu: float) -> np.ndarray:
    """(T, C) minimiser of sum_t lam[t, c] (x[t] - y[t])^2 + mu sum_t (x[t+1] - 2 x[t] + x[t-1])^2
    for each channel c (`lam` (T, C) >= 0 data weights, `mu` >= 0)."""
    from scipy.linalg import solve_banded
    y = np.asarray(y, np.float64)
    lam = np.asarray(lam, np.float64)
    T, C = y.shape
    if T < 3 or mu <= 0:
        return y.copy()
    main = np.full(T, 6.0)
    main[[0, -1]] = 1.0
    main[[1, -2]] += -1.0
    if T == 3:
        main[1] = 4.0
    off1 = np.full(T - 1, -4.0)
    off1[[0, -1]] = -2.0
    ab = np.zeros((5, T))
    ab[0, 2:] = mu
    ab[1, 1:] = mu * off1
    ab[3, :-1] = mu * off1
    ab[4, :-2] = mu
    out = np.empty_like(y)
    ridge = 1e-9 * mu  # keeps channels without data (lam = 0 everywhere) solvable
    for c in range(C):
        band = ab.copy()
        band[2] = mu * main + lam[:, c] + ridge
        out[:, c] = solve_banded((2, 2), band, lam[:, c] * y[:, c], check_finite=False)
    return out


def _robust_smooth(y: np.ndarray, lam: np.ndarray, mu: float, delta: float, group: int,
                   rounds: int = 2) -> np.ndarray:
    """`smooth_channels`, then `rounds` Huber reweightings on the residual norm of each group of
    `group` consecutive channels."""
    x = smooth_channels(y, lam, mu)
    T, C = y.shape
    for _ in range(rounds):
        r = np.linalg.norm((x - y).reshape(T, C // group, group), axis=-1)
        w = np.where(r <= delta, 1.0, delta / np.maximum(r, 1e-12))
        x = smooth_channels(y, lam * np.repeat(w, group, axis=1), mu)
    return x


def _warm_start(inputs: PoseInputs, take: _Take, init: OptState, p: RoshiOptParams) -> OptState:
    T = init.R_local.shape[0]
    fps4 = inputs.rate_hz ** 4
    mu_rot = p.w_smooth_rot * fps4
    delta = math.radians(p.huber_imu_deg)
    # local rotations (rotation vectors), data weight where the joint's own bone was seen
    lam = np.full((T, NUM_JOINTS - 1), p.w_imu)
    for k, j in enumerate(SEGMENT_JOINTS):
        if j > 0:
            lam[:, j - 1] *= take.imu_w[:, k]
    v = _robust_smooth(so3_log(init.R_local).reshape(T, -1), np.repeat(lam, 3, axis=1), mu_rot,
                       delta, 3)
    R_local = so3_exp_np(v.reshape(T, NUM_JOINTS - 1, 3))
    # root rotation: sign-continuous quaternions (|dq| ~ angle / 2, hence the halved threshold)
    q = matrix_to_quat(init.R_world_root)
    q[1:] *= np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0, -1.0, 1.0))[:, None]
    q = _robust_smooth(q, np.repeat(p.w_imu * take.imu_w[:, :1], 4, axis=1), mu_rot,
                       0.5 * delta, 4)
    R_root = quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))
    # root translation from the head through the smoothed rotations, smoothed
    t_raw = _root_from_head(take, R_root, R_local, inputs.skeleton)
    t_root = _robust_smooth(t_raw, np.repeat(p.w_head_pos * take.head_w[:, None], 3, axis=1),
                            p.w_smooth_root * fps4, p.huber_head_pos_m, 3)
    return OptState(R_world_root=R_root, R_local=R_local, t_world_root=t_root)


def warm_start(inputs: PoseInputs, params: RoshiOptParams = RoshiOptParams()) -> OptState:
    """The smoothed initialisation L-BFGS starts from (module docstring)."""
    take = _targets(inputs)
    return _warm_start(inputs, take, _initial_state(inputs, take), params)


# --------------------------------------------------------------------------------------------
# torch pieces: exp map, forward kinematics of the active joints, the objective


def _exp_quat(v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Rotation vectors (..., 3) -> (R (..., 3, 3), q_w (..., 1), q_xyz (..., 3)) with q_w >= 0
    for angles <= pi; smooth at 0 in float32 (half-angle forms)."""
    th2 = (v * v).sum(-1, keepdim=True)
    th = torch.sqrt(th2 + 1e-12)
    sh, ch = torch.sin(0.5 * th), torch.cos(0.5 * th)
    s = sh / th                      # sin(th/2) / th
    a = 2.0 * s * ch                 # sin(th) / th
    b = 2.0 * s * s                  # (1 - cos th) / th^2
    av = a * v
    ax, ay, az = av.unbind(-1)
    zero = torch.zeros_like(ax)
    K = torch.stack([zero, -az, ay, az, zero, -ax, -ay, ax, zero], dim=-1).view(v.shape + (3,))
    eye = torch.eye(3, dtype=v.dtype, device=v.device)
    R = (b * v).unsqueeze(-1) * v.unsqueeze(-2) + K + (1.0 - b * th2).unsqueeze(-1) * eye
    return R, ch, s * v


def active_fk(R_root: torch.Tensor, L: torch.Tensor, off: dict[str, torch.Tensor]
              ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Forward kinematics of what the objective needs, with the root at the origin.

    R_root (..., 3, 3); L (..., 17, 3, 3) local rotations of `ACTIVE_JOINTS`; `off` from
    `_offset_tensors`. Returns (G_trk (..., 9, 3, 3) global rotations of joints 0, 1, 2, 4, 5, 16,
    17, 18, 19; G_head (..., 3, 3); p_head (..., 3); p_feet (..., 4, 3) of joints 7, 8, 10, 11),
    equal to `body.fk.forward_kinematics` on those joints."""
    G0 = R_root.unsqueeze(-3)
    Ga = G0 @ L[..., 0:3, :, :]                    # 1, 2, 3
    Gb = Ga @ L[..., 3:6, :, :]                    # 4, 5, 6
    Gc = Gb @ L[..., 6:9, :, :]                    # 7, 8, 9
    Gd = Gc[..., 2:3, :, :] @ L[..., 9:12, :, :]   # 12, 13, 14 (parent 9)
    Ge = Gd @ L[..., 12:15, :, :]                  # 15, 16, 17
    Gf = Ge[..., 1:3, :, :] @ L[..., 15:17, :, :]  # 18, 19
    pa = G0 @ off["a"]                             # (..., 3, 3, 1): 1, 2, 3
    pb = pa + Ga @ off["b"]                        # 4, 5, 6
    pc = pb + Gb @ off["c"]                        # 7, 8, 9
    p_toe = pc[..., 0:2, :, :] + Gc[..., 0:2, :, :] @ off["toe"]          # 10, 11
    p12 = pc[..., 2, :, :] + Gc[..., 2, :, :] @ off["neck"]
    p15 = p12 + Gd[..., 0, :, :] @ off["head"]
    G_trk = torch.cat([G0, Ga[..., 0:2, :, :], Gb[..., 0:2, :, :], Ge[..., 1:3, :, :], Gf], dim=-3)
    p_feet = torch.cat([pc[..., 0:2, :, :], p_toe], dim=-3).squeeze(-1)
    return G_trk, Ge[..., 0, :, :], p15.squeeze(-1), p_feet


def _offset_tensors(offsets_m: np.ndarray, **kw: Any) -> dict[str, torch.Tensor]:
    o = np.array(offsets_m, np.float64)[..., None]
    return {"a": torch.as_tensor(o[[1, 2, 3]], **kw), "b": torch.as_tensor(o[[4, 5, 6]], **kw),
            "c": torch.as_tensor(o[[7, 8, 9]], **kw), "toe": torch.as_tensor(o[[10, 11]], **kw),
            "neck": torch.as_tensor(o[12], **kw), "head": torch.as_tensor(o[15], **kw)}


def _huber(r2: torch.Tensor, delta: float) -> torch.Tensor:
    """Huber loss of r given r^2: r^2 up to delta, 2 delta r - delta^2 beyond (C1)."""
    d2 = delta * delta
    return torch.where(r2 <= d2, r2, 2.0 * delta * torch.sqrt(r2.clamp_min(d2)) - d2)


@dataclass
class _Batch:
    """One batch of windows (torch, (B, W, ...))."""

    R_root0: torch.Tensor   # (B, W, 3, 3) root rotation the correction w applies to
    v0: torch.Tensor        # (B, W, 17, 3) start rotation vectors of the active joints
    d0: torch.Tensor        # (B, W, 3) start head residual
    R_cpf: torch.Tensor     # (B, W, 3, 3)
    p_cpf: torch.Tensor     # (B, W, 3)
    head_w: torch.Tensor    # (B, W)
    R_imu: torch.Tensor     # (B, W, 9, 3, 3) in `_IMU_FK_ORDER`
    imu_w: torch.Tensor     # (B, W, 9)
    contacts: torch.Tensor  # (B, W, 4)


class _Objective:
    """The objective's constants (skeleton, limits, weights) on a device."""

    def __init__(self, inputs: PoseInputs, p: RoshiOptParams, device: torch.device,
                 dtype: torch.dtype) -> None:
        sk = inputs.skeleton
        kw = {"device": device, "dtype": dtype}
        self.kw = kw
        self.fps = float(inputs.rate_hz)
        self.off = _offset_tensors(sk.offsets_m, **kw)
        T_hc = np.asarray(sk.T_head_cpf, np.float64)
        self.R_head_cpf = torch.as_tensor(quat_to_matrix(T_hc[:4]), **kw)
        self.t_head_cpf = torch.as_tensor(T_hc[4:].copy(), **kw)
        self.limits = LimitPenalty(ACTIVE_JOINTS, device=device, dtype=dtype)
        self.neutral = torch.as_tensor(_NEUTRAL[:, None], **kw)
        self.rest_heights = foot_rest_heights_m(sk)
        self.min_z = torch.as_tensor(float(inputs.floor_z)
                                     + p.floor_clearance_fraction * self.rest_heights, **kw)
        self.floor_z = float(inputs.floor_z)
        self.weights = p.weights()
        self.delta = {"head_pos": p.huber_head_pos_m,
                      "head_rot": 2.0 * math.sin(math.radians(p.huber_head_rot_deg) / 2.0),
                      "imu": 2.0 * math.sin(math.radians(p.huber_imu_deg) / 2.0)}
        self.contact_config = p.contact_config()

    def batch(self, take: _Take, start: OptState, d0: np.ndarray, spans: list[tuple[int, int]]
              ) -> _Batch:
        """Windows `spans` (equal lengths) of the targets, the start state and its head residual
        d0 (T, 3)."""
        def cut(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(np.stack([x[a:b] for a, b in spans]), **self.kw)
        R_local = np.stack([start.R_local[a:b][:, _ACTIVE_LOCAL] for a, b in spans])
        return _Batch(R_root0=cut(start.R_world_root),
                      v0=torch.as_tensor(so3_log(R_local), **self.kw), d0=cut(d0),
                      R_cpf=cut(take.R_cpf), p_cpf=cut(take.p_cpf), head_w=cut(take.head_w),
                      R_imu=cut(take.R_imu[:, _IMU_PERM]), imu_w=cut(take.imu_w[:, _IMU_PERM]),
                      contacts=torch.zeros((len(spans), spans[0][1] - spans[0][0], 4), **self.kw))

    def pose(self, v: torch.Tensor, R_root: torch.Tensor, d: torch.Tensor, data: _Batch
             ) -> dict[str, torch.Tensor]:
        """Everything the terms need, from the variables."""
        L, qw, qv = _exp_quat(v)
        G_trk, G_head, p_head, p_feet = active_fk(R_root, L, self.off)
        p_cpf_rel = p_head + (G_head @ self.t_head_cpf.unsqueeze(-1)).squeeze(-1)
        t_root = data.p_cpf - p_cpf_rel + d
        return {"v": v, "L": L, "qw": qw, "qv": qv, "R_root": R_root, "d": d,
                "G_trk": G_trk, "R_cpf": G_head @ self.R_head_cpf, "t_root": t_root,
                "feet": p_feet + t_root.unsqueeze(-2)}

    def terms(self, s: dict[str, torch.Tensor], data: _Batch) -> dict[str, torch.Tensor]:
        """Term name -> unweighted value (summed over joints, averaged over frames)."""
        B, W = s["v"].shape[:2]
        n = float(B * W)
        fps2 = self.fps * self.fps
        d = s["d"]
        hub = self.delta
        out = {"head_pos": (_huber((d * d).sum(-1), hub["head_pos"]) * data.head_w).sum() / n}
        r2 = 3.0 - (s["R_cpf"] * data.R_cpf).sum((-1, -2))  # = ||R - R*||_F^2 / 2
        out["head_rot"] = (_huber(r2.clamp_min(0.0), hub["head_rot"]) * data.head_w).sum() / n
        r2 = 3.0 - (s["G_trk"] * data.R_imu).sum((-1, -2))
        out["imu"] = (_huber(r2.clamp_min(0.0), hub["imu"]) * data.imu_w).sum() / n
        out["limits"] = self.limits(s["qw"], s["qv"]).sum() / n
        zero = s["v"].sum() * 0.0
        if W >= 3:
            L, R = s["L"], s["R_root"]
            a_loc = L[:, 2:] - 2.0 * L[:, 1:-1] + L[:, :-2]
            a_root = R[:, 2:] - 2.0 * R[:, 1:-1] + R[:, :-2]
            a2 = (a_loc * a_loc).sum() + (a_root * a_root).sum()
            out["smooth_rot"] = 0.5 * fps2 * fps2 * a2 / n
            t = s["t_root"]
            a_t = t[:, 2:] - 2.0 * t[:, 1:-1] + t[:, :-2]
            out["smooth_root"] = fps2 * fps2 * (a_t * a_t).sum() / n
        else:
            out["smooth_rot"] = out["smooth_root"] = zero
        feet = s["feet"]
        if W >= 2:
            vel = feet[:, 1:] - feet[:, :-1]
            c = data.contacts[:, 1:] * data.contacts[:, :-1]
            out["skate"] = fps2 * (c * (vel * vel).sum(-1)).sum() / n
        else:
            out["skate"] = zero
        out["floor"] = (torch.relu(self.min_z - feet[..., 2]) ** 2).sum() / n
        out["neutral"] = (s["v"] * s["v"] * self.neutral).sum() / n
        return out

    def total(self, terms: dict[str, torch.Tensor]) -> torch.Tensor:
        return sum(self.weights[k] * terms[k] for k in TERMS)

    def contacts(self, feet: torch.Tensor) -> torch.Tensor:
        """(B, W, 4) contact probabilities of each window's feet (B, W, 4, 3)."""
        f = feet.detach().to("cpu", torch.float64).numpy()
        c = np.stack([foot_contact_probabilities(fw, self.floor_z, self.fps, self.rest_heights,
                                                 self.contact_config) for fw in f])
        return torch.as_tensor(c, **self.kw)


# --------------------------------------------------------------------------------------------
# windows and the solver


def window_spans(T: int, window: int, overlap: int) -> list[tuple[int, int]]:
    """[(start, stop)] covering frames 0..T: windows of `window` frames (one of T frames when
    T <= window) stepping by `window - overlap`; the last window ends at T."""
    if T <= window:
        return [(0, T)]
    starts = list(range(0, T - window, window - overlap)) + [T - window]
    return [(a, a + window) for a in starts]


def _blend_weights(length: int, overlap: int, first: bool, last: bool) -> np.ndarray:
    """(length,) ramp weights: rising over the first `overlap` frames unless `first`, falling
    over the last `overlap` unless `last`."""
    w = np.ones(length)
    if overlap > 0:
        ramp = (np.arange(length) + 1.0) / (overlap + 1.0)
        if not first:
            w = np.minimum(w, ramp)
        if not last:
            w = np.minimum(w, ramp[::-1])
    return w


def _hat_basis(W: int, spacing: int) -> np.ndarray:
    """(W, n) linear-interpolation ("hat") functions with knots every `spacing` frames (and at
    the last frame): a coarse copy of the variables that moves `spacing` frames at once."""
    knots = np.unique(np.append(np.arange(0, W, spacing), W - 1)).astype(np.float64)
    t = np.arange(W, dtype=np.float64)
    idx = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, knots.size - 2)
    u = (t - knots[idx]) / (knots[idx + 1] - knots[idx])
    M = np.zeros((W, knots.size))
    M[np.arange(W), idx] = 1.0 - u
    M[np.arange(W), idx + 1] += u
    return M


def _solve_batch(obj: _Objective, data: _Batch, p: RoshiOptParams,
                 cancel: Callable[[], None]) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """L-BFGS on one batch; returns ({R_root (B, W, 3, 3), L (B, W, 17, 3, 3), t_root (B, W, 3)}
    as float64 numpy, {iterations, function_evaluations})."""
    B, W = data.v0.shape[:2]
    nj = len(ACTIVE_JOINTS)
    X0 = torch.cat([data.v0.reshape(B, W, nj * 3), torch.zeros((B, W, 3), **obj.kw), data.d0],
                   dim=-1)                                    # (B, W, C): v, w, d per frame
    C = X0.shape[-1]
    bases = [torch.as_tensor(_hat_basis(W, k), **obj.kw) for k in
             (_COARSE_SPACINGS if p.multiresolution else ()) if k < W]
    sizes = [W] + [M.shape[1] for M in bases]
    x = torch.cat([X0.reshape(-1)] + [torch.zeros(B * n * C, **obj.kw) for n in sizes[1:]])
    x.requires_grad_(True)

    def state(xx: torch.Tensor) -> dict[str, torch.Tensor]:
        parts = torch.split(xx, [B * n * C for n in sizes])
        X = parts[0].view(B, W, C)
        for M, z, n in zip(bases, parts[1:], sizes[1:]):
            X = X + torch.einsum("tn,bnc->btc", M, z.view(B, n, C))
        v = X[..., :nj * 3].reshape(B, W, nj, 3)
        R_root = data.R_root0 @ _exp_quat(X[..., nj * 3:nj * 3 + 3])[0]
        return obj.pose(v, R_root, X[..., nj * 3 + 3:], data)

    stats = {"iterations": 0, "function_evaluations": 0, "extra_passes": 0}
    for k in range(p.contact_passes + p.extra_passes):
        cancel()
        with torch.no_grad():
            feet = state(x)["feet"]
        if k >= p.contact_passes:  # an extra round only while feet are through the floor
            if float((obj.min_z - feet[..., 2]).max()) <= p.floor_tolerance_m:
                break
            stats["extra_passes"] += 1
        data.contacts = obj.contacts(feet)
        if p.iterations == 0:
            continue
        opt = torch.optim.LBFGS([x], lr=1.0, max_iter=p.iterations, history_size=p.lbfgs_history,
                                line_search_fn="strong_wolfe", tolerance_grad=1e-10,
                                tolerance_change=1e-14)

        def closure() -> torch.Tensor:
            opt.zero_grad()
            loss = obj.total(obj.terms(state(x), data))
            loss.backward()
            return loss

        opt.step(closure)
        st = opt.state[x]
        stats["iterations"] += int(st.get("n_iter", 0))
        stats["function_evaluations"] += int(st.get("func_evals", 0))
    with torch.no_grad():
        s = state(x)
    out = {k: s[k].detach().to("cpu", torch.float64).numpy() for k in ("R_root", "L", "t_root")}
    return out, stats


def _device(name: str) -> torch.device:
    if str(name).startswith("cuda") and not torch.cuda.is_available():
        raise RoshiError("CUDA is not available on this machine", field="device",
                         hint="use --device cpu")
    return torch.device(name)


def solve(inputs: PoseInputs, params: RoshiOptParams = RoshiOptParams(), *, device: str = "cpu",
          progress: Callable[[float, str], None] | None = None,
          cancel: Callable[[], None] | None = None) -> tuple[OptState, dict[str, Any]]:
    """roshi-opt on `inputs` (module docstring). Returns the solution and solver stats
    (iterations, function_evaluations, windows, batches, seconds, warm_start_seconds).
    `progress(fraction, message)` is called per batch; `cancel()` between solver rounds (it
    raises to stop)."""
    T = len(inputs)
    if T == 0:
        raise RoshiError("roshi-opt got a take without frames", path=inputs.session_dir or None)
    params.check()
    dev = _device(device)
    threads = torch.get_num_threads()
    if dev.type == "cpu" and params.cpu_threads > 0:
        torch.set_num_threads(params.cpu_threads)
    try:
        return _solve(inputs, params, dev, progress, cancel)
    finally:
        torch.set_num_threads(threads)


def _solve(inputs: PoseInputs, params: RoshiOptParams, dev: torch.device,
           progress: Callable[[float, str], None] | None,
           cancel: Callable[[], None] | None) -> tuple[OptState, dict[str, Any]]:
    t0 = time.perf_counter()
    T = len(inputs)
    obj = _Objective(inputs, params, dev, torch.float64 if params.dtype == "float64"
                     else torch.float32)
    take = _targets(inputs)
    init = _initial_state(inputs, take)
    start = _warm_start(inputs, take, init, params) if params.warm_start else init
    d0 = start.t_world_root - _root_from_head(take, start.R_world_root, start.R_local,
                                              inputs.skeleton)
    t_warm = time.perf_counter() - t0
    spans = window_spans(T, params.window_frames, params.overlap_frames)
    acc_q = np.zeros((T, 1 + len(ACTIVE_JOINTS), 4))
    acc_t = np.zeros((T, 3))
    acc_w = np.zeros(T)
    stats: dict[str, Any] = {"iterations": 0, "function_evaluations": 0, "windows": len(spans),
                             "batches": 0, "extra_passes": 0}
    cancel = cancel or (lambda: None)
    nb = params.windows_per_batch
    for b0 in range(0, len(spans), nb):
        batch = spans[b0:b0 + nb]
        if progress is not None:
            progress(b0 / len(spans), f"{METHOD}: windows {b0 + 1}-{b0 + len(batch)} of "
                     f"{len(spans)}")
        out, st = _solve_batch(obj, obj.batch(take, start, d0, batch), params, cancel)
        stats["iterations"] += st["iterations"]
        stats["function_evaluations"] += st["function_evaluations"]
        stats["extra_passes"] += st["extra_passes"]
        stats["batches"] += 1
        for k, (a, b) in enumerate(batch):
            w = _blend_weights(b - a, params.overlap_frames, a == 0, b == T)
            q = matrix_to_quat(np.concatenate([out["R_root"][k][:, None], out["L"][k]], axis=1))
            q = np.where(np.sum(acc_q[a:b] * q, axis=-1, keepdims=True) < 0, -q, q)
            acc_q[a:b] += w[:, None, None] * q
            acc_t[a:b] += w[:, None] * out["t_root"][k]
            acc_w[a:b] += w
    R = quat_to_matrix(acc_q / np.linalg.norm(acc_q, axis=-1, keepdims=True))
    R_local = start.R_local.copy()
    R_local[:, _ACTIVE_LOCAL] = R[:, 1:]
    sol = OptState(R_world_root=R[:, 0], R_local=R_local, t_world_root=acc_t / acc_w[:, None])
    stats.update(seconds=time.perf_counter() - t0, warm_start_seconds=t_warm, frames=T,
                 rate_hz=float(inputs.rate_hz), device=str(dev))
    return sol, stats


def evaluate_terms(inputs: PoseInputs, state: OptState, contacts: np.ndarray | None = None,
                   params: RoshiOptParams = RoshiOptParams(), *, chunk_frames: int = 4096
                   ) -> dict[str, float]:
    """The objective's terms (unweighted, `TERMS`) of a motion over the whole take (float64, CPU,
    in chunks). `contacts` (T, 21) as in PoseResult; default: estimated from `state`."""
    T = len(inputs)
    obj = _Objective(inputs, params, torch.device("cpu"), torch.float64)
    take = _targets(inputs)
    if contacts is None:
        contacts = estimate_foot_contacts(state.joints(inputs.skeleton.offsets_m), inputs.floor_z,
                                          obj.fps, obj.rest_heights, params.contact_config())
    c4 = np.asarray(contacts, np.float64)[:, [j - 1 for j in FOOT_JOINTS]]
    d = state.t_world_root - _root_from_head(take, state.R_world_root, state.R_local,
                                             inputs.skeleton)
    sums = dict.fromkeys(TERMS, 0.0)
    for a in range(0, T, chunk_frames):
        b = min(T, a + chunk_frames)
        data = obj.batch(take, state, d, [(a, b)])
        data.contacts = torch.as_tensor(c4[None, a:b])
        with torch.no_grad():
            terms = obj.terms(obj.pose(data.v0, data.R_root0, data.d0, data), data)
        for k in TERMS:
            sums[k] += float(terms[k]) * (b - a)
    return {k: sums[k] / T for k in TERMS}


# --------------------------------------------------------------------------------------------
# the method


def run_roshi_opt(inputs: PoseInputs, config: MethodConfig | None = None) -> PoseResult:
    """The roshi-opt pose method (module docstring): `PoseInputs` -> `PoseResult`."""
    config = config or MethodConfig()
    params = RoshiOptParams.from_params(dict(config.params))
    config.report(0.0, f"{METHOD}: initialising")
    sol, stats = solve(inputs, params, device=config.device,
                       progress=lambda f, m: config.report(0.9 * f, m),
                       cancel=config.check_cancel)
    config.report(0.9, f"{METHOD}: contacts and residuals")
    J = sol.joints(inputs.skeleton.offsets_m)
    contacts = estimate_foot_contacts(J, inputs.floor_z, inputs.rate_hz,
                                      foot_rest_heights_m(inputs.skeleton),
                                      params.contact_config())
    weights = params.weights()
    res0 = evaluate_terms(inputs, initial_state(inputs), contacts, params)
    res1 = evaluate_terms(inputs, sol, contacts, params)
    valid = np.asarray(inputs.head_valid, bool) & np.all(np.isfinite(inputs.T_world_cpf), axis=1)
    prov = base_provenance(inputs, METHOD, config, params=asdict(params))
    prov.update({
        "solver": "L-BFGS (torch, strong Wolfe) over blended windows, warm-started by "
                  "per-channel smoothing",
        "root_translation": "head target minus the FK CPF offset, plus the head residual",
        "iterations": stats["iterations"],
        "function_evaluations": stats["function_evaluations"],
        "windows": stats["windows"],
        "extra_passes": stats["extra_passes"],
        "seconds": round(stats["seconds"], 3),
        "real_time_factor": round(stats["seconds"] / max(inputs.duration_s, 1e-9), 4),
        "residuals": {"initial": res0, "final": res1,
                      "initial_weighted_total": sum(weights[k] * res0[k] for k in TERMS),
                      "final_weighted_total": sum(weights[k] * res1[k] for k in TERMS)},
        "config_identity": config.identity(),
    })
    result = make_pose_result(inputs, method=METHOD, R_world_root=sol.R_world_root,
                              t_world_root=sol.t_world_root, R_local=sol.R_local, valid=valid,
                              contacts=contacts, provenance=prov)
    config.report(1.0, f"{METHOD}: done")
    return result
