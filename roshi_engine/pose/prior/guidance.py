"""Guidance between diffusion steps: a damped Gauss-Newton (Levenberg-Marquardt) solve in torch
that pulls the denoiser's predicted local rotations towards what the head and the IMUs observe.

Variables: the local rotations R_local (T, 21, 3, 3) of a run of frames, perturbed on the right,
R_local[j] <- R_local[j] exp(delta_j), delta radians (a tangent-space parametrisation), for the
17 joints of `VAR_JOINTS` (feet and wrists keep the prediction). The root is not a variable: every iterate puts the pelvis where the head
allows, T_world_root = `body.fk.root_from_cpf_torch(T_world_cpf, R_local, skeleton)`, so the
head-pose consistency is built into every residual (bending the spine or neck moves the whole
body under the fixed head).

Residuals (weights in `GuidanceWeights`; each is multiplied by its weight before squaring;
`term_costs` reports them by name, (1) and (2) together as "imu_rel", pelvis and thighs as
"imu_world"):

EgoAllo's terms (brentyi/egoallo `guidance_optimizer_jax`, "no_hands" mode; both methods):
- `prior_rot`    log(R0^T R) per joint: stay near the denoiser's prediction R0;
- `prior_pos`    torso joints (hips, spine1-3) positions vs the prediction's (metres);
- `rot_smooth`   log(R_t^T R_t+1) per joint;
- `delta_smooth` change between frames of the correction R0^T R;
- `vel_smooth`   log((R_t^T R_t+1)^T (R_t+1^T R_t+2)) per joint (second difference);
- `skate`        feet (ankles, feet: joints 7, 8, 10, 11) that the prediction marks in contact
                 (mean contact of frames t, t+1) must not move: c (p_t - p_t+1), metres;
- `floor`        the same feet not below the floor: max(0, floor_z + clearance - p_z), with the
                 joint's rest-pose clearance above the sole (not in EgoAllo's release).
IMU terms (`roshi`; the paper's three, then ours); the IMU bones are `PoseInputs.R_world_B`
(T, 9, 3, 3) in `SEGMENTS` order, already in the SLAM world; a term drops out (weight 0) where a
bone it uses is invalid (`bone_valid`):
- `imu_local`  (1) hip, knee, elbow local rotations vs the ones the tracked bones imply,
               R_local = R_world_B[parent]^T R_world_B[child] (pelvis/thigh, thigh/shin,
               upper arm/forearm);
- `imu_chain`  (2) pelvis -> upper arm rotation, R_world_B[pelvis]^T R_world_B[upper arm],
               vs the model's chain (spine1-3, collar, shoulder);
- `imu_delta`  (3) frame-to-frame change of each tracked bone's pelvis-relative rotation;
- `imu_pelvis` pelvis orientation: the model's pelvis (which hangs from the head through the
               spine) vs the pelvis IMU, i.e. R_world_cpf^T R_world_B[pelvis] both ways;
- `imu_thigh`  thigh world orientations.

Solver: Levenberg-Marquardt (Gauss-Newton) with analytic Jacobians. A perturbation delta_j
rotates, in the world, by w = R_world_B[j] delta_j either joint j's subtree (joints off the
pelvis-head chain) or, for spine1-3/neck/head, everything except j's subtree (the head stays
put): this gives every Jacobian in closed form (`influence_signs`; checked against autograd in
the tests). The per-joint prior/smoothness residuals use the identity for the SO(3) log's
Jacobian (they stay small). Only the 17 joints in `VAR_JOINTS` move (51 unknowns per frame);
every multi-joint residual lives in one of two column blocks (arms + spine, spine + head + legs).

The normal equations are block-banded in time: a residual couples frames t..t+k (k <= 2). The
per-joint coupling of frames t and t+2 is bounded on the diagonal, which leaves a
block-tridiagonal majoriser (51 x 51 blocks) of the Gauss-Newton Hessian; it is solved exactly
(`block_tridiagonal_solve`: block Cholesky forward in time, back substitution) in slabs of
`solve_frames` (128) frames, all slabs of a chunk in one batch, the couplings between slabs
majorised away (their frames' diagonal blocks count each multi-frame residual k+1 times). So
every accepted step decreases the cost of the linearised problem. Damping: H + lambda diag(H),
lambda from `lambda_initial`, /3 after an accepted step, x4 after a rejected one. EgoAllo runs
5 iterations after every sampling step and 20 at the end; with exact banded steps 1-2
iterations per step and ~5 at the end reach the same residuals here (bench/pose_speed.py).

The slab cuts move by half a slab every other iteration. Long takes are cut into chunks of
`GuidanceConfig.chunk_frames` (1024) frames solved one after another (re-solving the last 32
frames of the previous chunk), each with two context frames on either side held fixed: the
Jacobians of one chunk at a time (~40 KB per frame) bound the memory.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any, Literal

import numpy as np
import torch

from roshi_engine.body.fk import forward_kinematics, root_from_cpf_torch
from roshi_engine.body.skeleton import Skeleton, pelvis_height_m, rest_joints
from roshi_engine.body.topology import NUM_JOINTS, chain_to_root
from roshi_engine.geometry.torch_so3 import quat_to_matrix, so3_exp, so3_log

__all__ = [
    "SEGMENT_JOINTS",
    "HEAD_CHAIN",
    "LOCAL_PAIRS",
    "CHAIN_PAIRS",
    "DELTA_BONES",
    "FOOT_JOINTS",
    "TORSO_JOINTS",
    "VAR_JOINTS",
    "GuidanceWeights",
    "EGOALLO_WEIGHTS",
    "ROSHI_WEIGHTS",
    "GuidanceConfig",
    "GuidanceTargets",
    "make_targets",
    "influence_signs",
    "residual_terms",
    "term_costs",
    "block_tridiagonal_solve",
    "guide",
    "guide_sequence",
]

SEGMENT_JOINTS: tuple[int, ...] = (0, 16, 17, 18, 19, 1, 2, 4, 5)
"""SMPL joint of each of the nine `link.segments.SEGMENTS` (pelvis, l/r upper arm, l/r forearm,
l/r thigh, l/r shin)."""
HEAD_CHAIN: tuple[int, ...] = (3, 6, 9, 12, 15)
"""spine1, spine2, spine3, neck, head: the joints between the pelvis and the CPF."""
LOCAL_PAIRS: tuple[tuple[int, int], ...] = ((0, 5), (0, 6), (5, 7), (6, 8), (1, 3), (2, 4))
"""Constraint (1): (parent segment, child segment) indices into SEGMENTS whose relative rotation
is the child joint's local rotation: left/right hip, left/right knee, left/right elbow."""
CHAIN_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (0, 2))
"""Constraint (2): pelvis -> left/right upper arm (segment indices)."""
DELTA_BONES: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7, 8)
"""Constraint (3): segments whose pelvis-relative rotation change between frames is matched."""
FOOT_JOINTS: tuple[int, ...] = (7, 8, 10, 11)
"""Ankles and feet (EgoAllo's skating joints)."""
TORSO_JOINTS: tuple[int, ...] = (1, 2, 3, 6, 9)
"""Hips and spine1-3 (EgoAllo's position-prior joints)."""
_PELVIS_SEG, _THIGH_SEGS = 0, (5, 6)


@dataclass(frozen=True)
class GuidanceWeights:
    """Residual weights (module docstring). EgoAllo's values for its terms."""

    prior_rot: float = 1.0
    """Local rotations vs the denoiser's prediction (per radian)."""
    prior_pos: float = 5.0
    """Torso joint positions vs the prediction (per metre)."""
    rot_smooth: float = 1.0
    """Local rotation change between frames."""
    delta_smooth: float = 10.0
    """Change of the correction between frames."""
    vel_smooth: float = 5.0
    """Second difference of the local rotations."""
    skate: float = 30.0
    """Foot motion while in contact (per metre)."""
    floor: float = 30.0
    """Foot below the floor (per metre)."""
    imu_local: float = 0.0
    """(1) hip/knee/elbow local rotations vs the IMUs."""
    imu_chain: float = 0.0
    """(2) pelvis -> upper arm relative rotations vs the IMUs."""
    imu_delta: float = 0.0
    """(3) frame-to-frame change of the pelvis-relative rotations vs the IMUs."""
    imu_pelvis: float = 0.0
    """Pelvis orientation (under the head) vs the pelvis IMU."""
    imu_thigh: float = 0.0
    """Thigh world orientations vs the thigh IMUs."""

    @property
    def uses_imu(self) -> bool:
        return any(getattr(self, f) > 0 for f in ("imu_local", "imu_chain", "imu_delta",
                                                   "imu_pelvis", "imu_thigh"))

    def to_dict(self) -> dict[str, float]:
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


EGOALLO_WEIGHTS = GuidanceWeights()
"""`egoallo`: EgoAllo's foot/smoothness terms (+ floor), no IMU."""
ROSHI_WEIGHTS = GuidanceWeights(imu_local=6.0, imu_chain=4.0, imu_delta=6.0, imu_pelvis=10.0,
                                imu_thigh=3.0, prior_pos=1.0)
"""`roshi`: EgoAllo's terms plus the IMU terms. imu_pelvis 10 and prior_pos 1 (the denoiser's
hip/spine positions weigh less than the pelvis IMU) were chosen on the benchmark's dev-mini split:
5.6 cm / 4.3° with imu_pelvis 3, prior_pos 5 → 4.2 cm / 4.0° (docs/benchmarks.md)."""


@dataclass(frozen=True)
class GuidanceConfig:
    """How much guidance, and where."""

    weights: GuidanceWeights = field(default_factory=GuidanceWeights)
    """Residual weights."""
    inner_iters: int = 5
    """LM iterations after each sampling step (EgoAllo: 5); 0 = none."""
    post_iters: int = 20
    """LM iterations on the final sample (EgoAllo: 20)."""
    inner_from_step: int = 0
    """First sampling step (0-based) that gets inner guidance (later = cheaper)."""
    lambda_initial: float = 1e-3
    """Initial LM damping lambda (H + lambda diag(H)); EgoAllo's jaxls solve starts at 0.1 in
    its own scaling. Divided by 3 after an accepted step, multiplied by 4 after a rejected one."""
    chunk_frames: int = 1024
    """Frames whose residuals and Jacobians are held at once (memory); longer takes are cut
    into chunks solved one after another with fixed context frames."""
    solve_frames: int = 128
    """Slab length of the block-tridiagonal solve (slabs of a chunk are solved as one batch;
    the coupling between slabs is majorised away)."""
    solver: Literal["banded", "block_jacobi"] = "banded"
    """Linear solve of each LM step: "banded" = exact block-tridiagonal (in time) solve per
    slab; "block_jacobi" = every frame alone with the majorising blocks (cheaper per step,
    much slower to converge under the smoothness terms)."""

    def with_(self, **changes: Any) -> GuidanceConfig:
        return replace(self, **changes)


@dataclass(frozen=True, eq=False)
class GuidanceTargets:
    """What the residuals compare against, on T frames (torch tensors, one dtype/device)."""

    R_world_cpf: torch.Tensor
    """(T, 3, 3) head (CPF) orientations."""
    p_world_cpf: torch.Tensor
    """(T, 3) CPF positions (m)."""
    offsets_m: torch.Tensor
    """(22, 3) skeleton offsets."""
    T_head_cpf: np.ndarray
    """(7,) CPF in the head joint frame."""
    floor_z: float
    """Floor height (world z, m)."""
    clearance_m: torch.Tensor
    """(4,) height of each `FOOT_JOINTS` joint above the sole in the rest pose (m)."""
    R_world_bones: torch.Tensor | None = None
    """(T, 9, 3, 3) IMU bone orientations (identity where invalid), or None."""
    bone_valid: torch.Tensor | None = None
    """(T, 9) float 0/1."""

    def __len__(self) -> int:
        return int(self.R_world_cpf.shape[0])

    def slice(self, a: int, b: int) -> GuidanceTargets:
        """Frames a..b-1."""
        return replace(self, R_world_cpf=self.R_world_cpf[a:b], p_world_cpf=self.p_world_cpf[a:b],
                       R_world_bones=(None if self.R_world_bones is None
                                      else self.R_world_bones[a:b]),
                       bone_valid=None if self.bone_valid is None else self.bone_valid[a:b])


def make_targets(T_world_cpf: np.ndarray, skeleton: Skeleton, floor_z: float, *,
                 R_world_B: np.ndarray | None = None, bone_valid: np.ndarray | None = None,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu"
                 ) -> GuidanceTargets:
    """Targets from numpy inputs: T_world_cpf (T, 7) (finite everywhere: fill gaps first),
    the skeleton, the floor, and optionally the IMU bones (T, 9, 3, 3) with validity (T, 9)."""
    Tc = torch.as_tensor(np.asarray(T_world_cpf, np.float64), dtype=dtype, device=device)
    rj = rest_joints(skeleton)
    sole = -pelvis_height_m(skeleton)   # sole height relative to the pelvis in the rest pose
    clear = np.maximum(rj[list(FOOT_JOINTS), 1] - sole, 0.0)
    Rb = vb = None
    if R_world_B is not None:
        valid = (np.ones(R_world_B.shape[:2], bool) if bone_valid is None
                 else np.asarray(bone_valid, bool))
        R = np.asarray(R_world_B, np.float64)
        valid = valid & np.all(np.isfinite(R), axis=(-1, -2))
        R = np.where(valid[..., None, None], np.nan_to_num(R), np.eye(3))
        Rb = torch.as_tensor(R, dtype=dtype, device=device)
        vb = torch.as_tensor(valid, dtype=dtype, device=device)
    return GuidanceTargets(
        R_world_cpf=quat_to_matrix(Tc[:, :4]), p_world_cpf=Tc[:, 4:].clone(),
        offsets_m=torch.as_tensor(np.array(skeleton.offsets_m), dtype=dtype, device=device),
        T_head_cpf=np.array(skeleton.T_head_cpf, np.float64), floor_z=float(floor_z),
        clearance_m=torch.as_tensor(clear, dtype=dtype, device=device),
        R_world_bones=Rb, bone_valid=vb)


# ------------------------------------------------------------------------------------------
# kinematic influence and small SO(3) helpers


def _subtree(j: int) -> set[int]:
    return {k for k in range(NUM_JOINTS) if j in chain_to_root(k)}


def influence_signs() -> np.ndarray:
    """(21, 22) S[j-1, k]: how a right perturbation exp(delta) of joint j's local rotation moves
    joint k's frame when the CPF is held fixed. With w = R_world_B[j] delta (world axis), k's
    orientation becomes exp(S w) R_world_B[k] and its position p_k + S w x (p_k - p_j):
    +1 for k in j's subtree (j off the pelvis-head chain), -1 for k outside j's subtree (j on
    the chain: the body turns under the head), else 0."""
    S = np.zeros((NUM_JOINTS - 1, NUM_JOINTS))
    for j in range(1, NUM_JOINTS):
        sub = _subtree(j)
        for k in range(NUM_JOINTS):
            if j in HEAD_CHAIN:
                S[j - 1, k] = 0.0 if k in sub else -1.0
            else:
                S[j - 1, k] = 1.0 if k in sub else 0.0
    return S


_S = influence_signs()

VAR_JOINTS: tuple[int, ...] = (13, 16, 18, 14, 17, 19, 3, 6, 9, 12, 15, 1, 4, 7, 2, 5, 8)
"""The joints guidance moves, in the order of the normal equations (arms, spine1-3, neck/head,
legs). The leaf joints (feet 10, 11 and wrists 20, 21) carry no constraint beyond the priors
and keep the prediction."""
_NV = 3 * len(VAR_JOINTS)
_VAR_IDX = torch.tensor([j - 1 for j in VAR_JOINTS])
_BLOCKS: tuple[tuple[int, int], ...] = ((0, 9), (6, 17))
"""Ranges of `VAR_JOINTS` positions: 0 = arms + spine1-3, 1 = spine1-3 + neck/head + legs.
Every residual that couples several joints lives in one block (its Jacobian has 27 or 33
columns)."""
_BLOCK_JOINTS: tuple[tuple[int, ...], ...] = tuple(VAR_JOINTS[a:b] for a, b in _BLOCKS)
_ARMS, _LEGS = 0, 1


def _hat(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(v.shape[:-1] + (3, 3))


def _jr_inv(r: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) inverse right Jacobian of SO(3): log(exp(r) exp(v)) ~ r + Jr^-1 v."""
    th2 = (r * r).sum(-1)[..., None, None]
    th = th2.clamp_min(1e-12).sqrt()
    small = th2 < 1e-6
    coef = torch.where(small, torch.full_like(th, 1.0 / 12.0),
                       1.0 / th2.clamp_min(1e-12)
                       - (1 + torch.cos(th)) / (2 * th * torch.sin(th).clamp_min(1e-9)))
    K = _hat(r)
    eye = torch.eye(3, dtype=r.dtype, device=r.device)
    return eye + 0.5 * K + coef * (K @ K)


def _log(R: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) -> (..., 3) rotation vectors: trace/skew formula, quaternion path near pi."""
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    w = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                     R[..., 1, 0] - R[..., 0, 1]], dim=-1)             # 2 sin(th) axis
    s = w.norm(dim=-1)
    th = torch.atan2(s, tr - 1.0)
    scale = torch.where(s < 1e-6, 0.5 + th * th / 12.0, th / s.clamp_min(1e-12))
    out = w * scale[..., None]
    near_pi = tr < -0.9
    if bool(near_pi.any()):
        out = torch.where(near_pi[..., None], so3_log(R), out)
    return out


def _T(x: torch.Tensor) -> torch.Tensor:
    return x.transpose(-1, -2)


# ------------------------------------------------------------------------------------------
# residuals and Jacobians

@dataclass
class _Term:
    """One residual group over frames t = 0..T-1-span (it couples frames t..t+span).

    Dense terms: r (T - span, m); jac = span+1 tensors (T - span, m, c), the Jacobian w.r.t.
    frame t+i's tangent coordinates of the joints of column block `block` (c = 3 x its joints).
    Per-joint terms (one residual per `VAR_JOINTS` joint, depending on that joint only):
    r (T - span, 17, 3); jac = span+1 maps P (T - span, 17, 3, 3) or None (identity), the
    Jacobian being `weight` P (the SO(3) log's Jacobian taken as the identity: these residuals
    stay small); `orth[i]` says P is a rotation (P^T P = I)."""
    name: str
    r: torch.Tensor
    jac: list[torch.Tensor | None] | None = None
    block: int = -1
    weight: float = 1.0
    orth: tuple[bool, ...] = ()

    @property
    def span(self) -> int:
        return 0 if self.jac is None else len(self.jac) - 1

    @property
    def per_joint(self) -> bool:
        return self.block < 0


class _Context:
    """Per-solve constants: the prediction, contacts, signs, the IMU targets."""

    def __init__(self, R_init: torch.Tensor, contacts: torch.Tensor, tg: GuidanceTargets,
                 w: GuidanceWeights) -> None:
        dev, dt = R_init.device, R_init.dtype
        self.tg, self.w = tg, w
        self.R_init = R_init
        self.R0v = R_init[:, _VAR_IDX.to(dev)]
        self.S = torch.as_tensor(_S, dtype=dt, device=dev)                     # (21, 22)
        c = contacts[:, [k - 1 for k in FOOT_JOINTS]].clamp(0.0, 1.0)
        self.c_pair = 0.5 * (c[:-1] + c[1:])                                   # (T-1, 4)
        with torch.no_grad():
            P0, _ = _fk(R_init, tg)
        self.p0_torso = P0[:, list(TORSO_JOINTS)]
        self.eye = torch.eye(3, dtype=dt, device=dev)


def _fk(R_local: torch.Tensor, tg: GuidanceTargets) -> tuple[torch.Tensor, torch.Tensor]:
    R_root, t_root = root_from_cpf_torch(tg.R_world_cpf, tg.p_world_cpf, R_local, tg.offsets_m,
                                         tg.T_head_cpf)
    return forward_kinematics(R_root, t_root, R_local, tg.offsets_m)


def _rot_jac(W: torch.Tensor, k_idx: list[int], sign: np.ndarray, block: int) -> torch.Tensor:
    """(T, K, 3, c): Jacobian of the right tangent of frames k (W_k^T W_j sign[k, j]) w.r.t.
    the block's joints; `sign` (K, 21) numpy."""
    bj = list(_BLOCK_JOINTS[block])
    sg = torch.as_tensor(sign[:, [j - 1 for j in bj]], dtype=W.dtype, device=W.device)
    G = torch.einsum("tkba,tjbc->tkajc", W[:, k_idx], W[:, bj]) * sg[None, :, None, :, None]
    return G.reshape(G.shape[0], G.shape[1], 3, 3 * len(bj))


def _pos_jac(P: torch.Tensor, W: torch.Tensor, k_idx: list[int], block: int) -> torch.Tensor:
    """(T, K, 3, c): Jacobian of joint positions p_k w.r.t. the block's joints."""
    bj = list(_BLOCK_JOINTS[block])
    sg = torch.as_tensor(_S[[j - 1 for j in bj]][:, k_idx].T, dtype=W.dtype, device=W.device)
    d = P[:, k_idx, None, :] - P[:, None, bj, :]                             # (T, K, nb, 3)
    G = -(_hat(d) @ W[:, None, bj]) * sg[None, :, :, None, None]            # (T, K, nb, 3, 3)
    return G.permute(0, 1, 3, 2, 4).reshape(G.shape[0], len(k_idx), 3, 3 * len(bj))


def _flat(J: torch.Tensor) -> torch.Tensor:
    return J.reshape(J.shape[0], -1, J.shape[-1])


def residual_terms(R_local: torch.Tensor, ctx: _Context, *, jac: bool = True) -> list[_Term]:
    """Every weighted residual group at R_local (T, 21, 3, 3), with Jacobians when `jac`."""
    tg, w = ctx.tg, ctx.w
    T = R_local.shape[0]
    P, W = _fk(R_local, tg)
    terms: list[_Term] = []
    Rv = R_local[:, _VAR_IDX.to(R_local.device)]                               # (T, 17, 3, 3)

    def joint_term(name: str, E: torch.Tensor, weight: float, parts: list, orth: tuple) -> None:
        terms.append(_Term(name, _log(E) * weight, parts if jac else None, -1, weight, orth))

    def dense_rot(name: str, E: torch.Tensor, wt: torch.Tensor, parts: list | None,
                  block: int) -> None:
        # E (T', K, 3, 3) residual rotations; wt (T', K); parts (T', K, 3, c) tangent maps
        r = _log(E)
        rr = (r * wt[..., None]).reshape(r.shape[0], -1)
        js = None
        if jac:
            Ji = _jr_inv(r) * wt[..., None, None]
            js = [_flat(Ji @ p) for p in parts]
        terms.append(_Term(name, rr, js, block))

    # --- EgoAllo's terms on the local rotations (per joint) ---
    e = _T(ctx.R0v) @ Rv                                                       # correction
    if w.prior_rot > 0:
        joint_term("prior_rot", e, w.prior_rot, [None], (True,))
    if T >= 2 and (w.rot_smooth > 0 or w.vel_smooth > 0):
        D = _T(Rv[:-1]) @ Rv[1:]
        if w.rot_smooth > 0:
            joint_term("rot_smooth", D, w.rot_smooth, [-_T(D), None], (True, True))
        if T >= 3 and w.vel_smooth > 0:
            A, B = D[:-1], D[1:]
            C = _T(A) @ B
            CT = _T(C)
            joint_term("vel_smooth", C, w.vel_smooth, [CT @ _T(A), -CT - _T(B), None],
                       (True, False, True))
    if T >= 2 and w.delta_smooth > 0:
        De = _T(e[:-1]) @ e[1:]
        joint_term("delta_smooth", De, w.delta_smooth, [-_T(De), None], (True, True))

    # --- feet and torso positions (leg block) ---
    need_pos = (w.prior_pos > 0) or (w.skate > 0 and T >= 2) or w.floor > 0
    if need_pos:
        ks = list(FOOT_JOINTS) + list(TORSO_JOINTS)
        Jp = _pos_jac(P, W, ks, _LEGS) if jac else None
        nf = len(FOOT_JOINTS)
        if w.prior_pos > 0:
            r = (P[:, list(TORSO_JOINTS)] - ctx.p0_torso) * w.prior_pos
            terms.append(_Term("prior_pos", r.reshape(T, -1),
                               [_flat(Jp[:, nf:] * w.prior_pos)] if jac else None, _LEGS))
        if w.skate > 0 and T >= 2:
            pf = P[:, list(FOOT_JOINTS)]
            cw = (ctx.c_pair * w.skate)[..., None]                               # (T-1, 4, 1)
            r = (pf[:-1] - pf[1:]) * cw
            js = None
            if jac:
                js = [_flat(Jp[:-1, :nf] * cw[..., None]), _flat(-Jp[1:, :nf] * cw[..., None])]
            terms.append(_Term("skate", r.reshape(T - 1, -1), js, _LEGS))
        if w.floor > 0:
            gap = tg.floor_z + tg.clearance_m - P[:, list(FOOT_JOINTS), 2]      # (T, 4)
            active = (gap > 0).to(P.dtype)
            r = gap * active * w.floor
            js = [(-Jp[:, :nf, 2] * (active * w.floor)[..., None])] if jac else None
            terms.append(_Term("floor", r, js, _LEGS))

    # --- IMU terms ---
    if w.uses_imu and tg.R_world_bones is not None:
        I, v = tg.R_world_bones, tg.bone_valid
        SJ = SEGMENT_JOINTS
        for block in (_ARMS, _LEGS):
            in_block = lambda seg: SJ[seg] in _BLOCK_JOINTS[block]               # noqa: E731
            # (1) hip/knee/elbow: relative rotation of the two tracked bones = the local rotation
            # (2) pelvis -> upper arm through the chain
            pairs = []
            if w.imu_local > 0:
                pairs += [(p, c, w.imu_local) for p, c in LOCAL_PAIRS if in_block(c)]
            if w.imu_chain > 0:
                pairs += [(p, c, w.imu_chain) for p, c in CHAIN_PAIRS if in_block(c)]
            if pairs:
                pa = [p for p, _, _ in pairs]
                ch = [c for _, c, _ in pairs]
                a = [SJ[i] for i in pa]
                b = [SJ[i] for i in ch]
                sign = (_S[:, b] - _S[:, a]).T
                target = _T(I[:, pa]) @ I[:, ch]
                M = _T(W[:, a]) @ W[:, b]
                wt = v[:, pa] * v[:, ch] * torch.as_tensor([x for _, _, x in pairs], dtype=W.dtype,
                                                         device=W.device)
                dense_rot("imu_rel", _T(target) @ M, wt,
                          [_rot_jac(W, b, sign, block)] if jac else None, block)
            # (3) frame-to-frame change of the pelvis-relative rotations
            ch = [c for c in DELTA_BONES if in_block(c)]
            if w.imu_delta > 0 and T >= 2 and ch:
                b = [SJ[i] for i in ch]
                a = [0] * len(b)
                sign = (_S[:, b] - _S[:, a]).T
                N = _T(I[:, [_PELVIS_SEG] * len(ch)]) @ I[:, ch]
                M = _T(W[:, a]) @ W[:, b]
                Dm = _T(M[:-1]) @ M[1:]
                E = _T(Dm) @ (_T(N[:-1]) @ N[1:])
                ok = v[:, ch] * v[:, [_PELVIS_SEG]]
                parts = None
                if jac:
                    G = _rot_jac(W, b, sign, block)
                    ET = _T(E)
                    parts = [(ET @ _T(Dm)) @ G[:-1], -(ET @ G[1:])]
                dense_rot("imu_delta", E, w.imu_delta * ok[:-1] * ok[1:], parts, block)
        # pelvis (under the head) and thigh world orientations: leg block
        segs, wts = [], []
        if w.imu_pelvis > 0:
            segs.append(_PELVIS_SEG)
            wts.append(w.imu_pelvis)
        if w.imu_thigh > 0:
            segs += list(_THIGH_SEGS)
            wts += [w.imu_thigh] * 2
        if segs:
            k = [SJ[s] for s in segs]
            wt = v[:, segs] * torch.as_tensor(wts, dtype=W.dtype, device=W.device)
            G = _rot_jac(W, k, _S[:, k].T, _LEGS) if jac else None
            dense_rot("imu_world", _T(I[:, segs]) @ W[:, k], wt, [G] if jac else None, _LEGS)
    return terms


def _cost(terms: list[_Term]) -> torch.Tensor:
    return sum((t.r * t.r).sum() for t in terms)


def term_costs(R_local: torch.Tensor, contacts: torch.Tensor, tg: GuidanceTargets,
               w: GuidanceWeights, R_init: torch.Tensor | None = None) -> dict[str, float]:
    """Sum of squared weighted residuals per term at R_local (T, 21, 3, 3) (diagnostics, tests);
    the prior terms are measured from `R_init` (default: R_local)."""
    ctx = _Context(R_local if R_init is None else R_init, contacts, tg, w)
    out: dict[str, float] = {}
    with torch.no_grad():
        for t in residual_terms(R_local, ctx, jac=False):
            out[t.name] = out.get(t.name, 0.0) + float((t.r * t.r).sum())
    return out


def _add_joint_blocks(H: torch.Tensor, M: torch.Tensor) -> None:
    """H (T, 51, 51) += block-diagonal of the per-joint blocks M (T, 17, 3, 3), in place."""
    nj = M.shape[1]
    Hv = H.view(H.shape[0], nj, 3, nj, 3).diagonal(dim1=1, dim2=3)      # (T, 3, 3, 17) view
    Hv += M.permute(0, 2, 3, 1)


def _normal_equations(terms: list[_Term], T: int, dt: torch.dtype, dev: torch.device,
                      cut: torch.Tensor | None = None
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A block-tridiagonal (in time) majoriser of the Gauss-Newton Hessian, in `VAR_JOINTS`
    order, and the exact gradient:

    - H0 (T, 51, 51) diagonal blocks, H1 (T-1, 51, 51) the blocks coupling frame t with t+1
      (H[t, t+1] = H1[t]): exact, except that the per-joint coupling of frames t and t+2 (the
      second-difference term) is bounded by adding w^2 I to both frames (|x^T C y| <= w^2 |x||y|
      for C = w^2 x a rotation);
    - at frames where `cut` (T,) is True (their coupling to a neighbour will be dropped by the
      solve), H0 also gets what majorises the dropped couplings: each residual spanning k+1
      frames counted k+1 times;
    - g (T, 51)."""
    nj = len(VAR_JOINTS)
    eye3 = torch.eye(3, dtype=dt, device=dev)
    Hm = torch.zeros(T, nj, 3, 3, dtype=dt, device=dev)          # per-joint diagonal blocks
    Hm1 = torch.zeros(max(T - 1, 0), nj, 3, 3, dtype=dt, device=dev)
    g = torch.zeros(T, _NV, dtype=dt, device=dev)
    gj = g.view(T, nj, 3)
    H0 = torch.zeros(T, _NV, _NV, dtype=dt, device=dev)
    H1 = torch.zeros(max(T - 1, 0), _NV, _NV, dtype=dt, device=dev)
    cutf = None if cut is None else cut.to(dt)
    for term in terms:
        assert term.jac is not None
        n = T - term.span
        # weight of the diagonal contributions on each frame: 1, or span+1 at cut frames
        fac = [None] * (term.span + 1)
        if term.span and cutf is not None:
            fac = [1.0 + term.span * cutf[i:i + n] for i in range(term.span + 1)]
        if term.per_joint:
            w2 = term.weight * term.weight
            Ps = [eye3 if Pm is None else Pm for Pm in term.jac]
            for i, Pm in enumerate(term.jac):
                f = w2 if fac[i] is None else w2 * fac[i][:, None]
                if Pm is None or term.orth[i]:
                    Hm[i:i + n].diagonal(dim1=-2, dim2=-1).add_(
                        f if fac[i] is None else f[..., None])
                else:
                    blk = _T(Pm) @ Pm
                    Hm[i:i + n] += blk * (f if fac[i] is None else f[..., None, None])
                gj[i:i + n] += term.weight * (term.r if Pm is None else
                                              (_T(Pm) @ term.r[..., None]).squeeze(-1))
            for i in range(term.span):
                for k in range(i + 1, term.span + 1):
                    if k - i == 1:
                        Hm1[i:i + n] += w2 * (_T(Ps[i]) @ Ps[k])
                    else:   # two frames apart: bound it on the diagonal
                        assert term.orth[i] and term.orth[k]
                        Hm[i:i + n].diagonal(dim1=-2, dim2=-1).add_(w2)
                        Hm[k:k + n].diagonal(dim1=-2, dim2=-1).add_(w2)
            continue
        a, b = _BLOCKS[term.block]
        sl = slice(3 * a, 3 * b)
        assert term.span <= 1, "dense residuals span at most two frames"
        for i, J in enumerate(term.jac):
            JT = _T(J)
            g[i:i + n, sl] += (JT @ term.r[..., None]).squeeze(-1)
            JJ = JT @ J
            H0[i:i + n, sl, sl] += JJ if fac[i] is None else JJ * fac[i][:, None, None]
        if term.span == 1:
            H1[:, sl, sl] += _T(term.jac[0]) @ term.jac[1]
    _add_joint_blocks(H0, Hm)
    if T > 1:
        _add_joint_blocks(H1, Hm1)
    return H0, H1, g


def block_tridiagonal_solve(A: torch.Tensor, B: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Solve [[A0, B0], [B0^T, A1, B1], ...] x = b for a batch of symmetric positive definite
    block-tridiagonal systems: A (S, L, n, n), B (S, L-1, n, n), b (S, L, n) -> x (S, L, n).
    Block Cholesky forward in time: S_t = A_t - Y_t-1^T Y_t-1 with S_t = L_t L_t^T,
    [Y_t | u_t] = L_t^-1 [B_t | b_t - Y_t-1^T u_t-1]; then back substitution
    x_t = L_t^-T (u_t - Y_t x_t+1). Batched over S (one Cholesky and one triangular solve per
    frame)."""
    S, L, n = b.shape
    Ls: list[torch.Tensor] = []
    Ys: list[torch.Tensor] = []
    us: list[torch.Tensor] = []
    At, bt = A[:, 0], b[:, 0:1].transpose(-1, -2)                      # (S, n, n), (S, n, 1)
    for t in range(L):
        Lt, _ = torch.linalg.cholesky_ex(At)
        rhs = bt if t == L - 1 else torch.cat([B[:, t], bt], dim=-1)      # (S, n, n+1)
        Yu = torch.linalg.solve_triangular(Lt, rhs, upper=False)
        Ls.append(Lt)
        us.append(Yu[..., -1:])
        if t < L - 1:
            Y = Yu[..., :n]
            Ys.append(Y)
            upd = _T(Y) @ Yu                                               # (S, n, n+1)
            At = A[:, t + 1] - upd[..., :n]
            bt = b[:, t + 1, :, None] - upd[..., n:]
    x = torch.linalg.solve_triangular(_T(Ls[-1]), us[-1], upper=True)
    xs = [x]
    for t in range(L - 2, -1, -1):
        x = torch.linalg.solve_triangular(_T(Ls[t]), us[t] - Ys[t] @ x, upper=True)
        xs.append(x)
    return torch.stack(xs[::-1], dim=1).squeeze(-1)


def _solve_step(terms: list[_Term], T: int, lam: float, free: torch.Tensor | None, *,
                solver: str, solve_frames: int, dt: torch.dtype, dev: torch.device,
                phase: int = 0) -> torch.Tensor:
    """The LM step (T, 51): (H + lam diag(H) + eps) step = -g with H the block-tridiagonal
    majoriser of `_normal_equations`. "banded": solved exactly in slabs of `solve_frames`
    frames (batched; the first slab is `phase` frames shorter, so alternating phases move the
    cuts), the coupling between slabs majorised away; "block_jacobi": every frame on its own
    (all couplings majorised)."""
    L = T if solver == "banded" else 1
    L = max(1, min(L, int(solve_frames)))
    front = int(phase) % L if L < T else 0
    nS = -(-(T + front) // L)
    pad = nS * L - T - front
    # frames whose neighbour lies in another slab get the majorising extra
    idx = torch.arange(T, device=dev) + front
    cut = (((idx % L) == 0) & (idx > front)) | (((idx % L) == L - 1) & (idx < T - 1 + front))
    A, H1, g = _normal_equations(terms, T, dt, dev, cut=cut)
    diag = A.diagonal(dim1=-2, dim2=-1)
    diag.mul_(1.0 + lam).add_(1e-6 * (1.0 + diag.mean(-1, keepdim=True)))
    Bc = H1
    eye = torch.eye(_NV, dtype=dt, device=dev)
    if free is not None:
        held = free < 0.5
        A[held] = eye
        g = g * free[:, None]
        if T > 1:
            Bc = Bc * (free[:-1] * free[1:])[:, None, None]
    if pad or front:
        A = torch.cat([eye.expand(front, _NV, _NV), A, eye.expand(pad, _NV, _NV)], dim=0)
        g = torch.cat([g.new_zeros(front, _NV), g, g.new_zeros(pad, _NV)], dim=0)
    Bfull = A.new_zeros(nS * L, _NV, _NV)
    if T > 1:
        Bfull[front:front + T - 1] = Bc
    Bs = Bfull.view(nS, L, _NV, _NV)[:, :L - 1]     # drop the couplings across slabs
    x = block_tridiagonal_solve(A.view(nS, L, _NV, _NV), Bs, -g.view(nS, L, _NV))
    x = x.reshape(nS * L, _NV)[front:front + T]
    if not bool(torch.isfinite(x).all()):
        raise FloatingPointError("guidance step is not finite")
    return x


def guide(R_local: torch.Tensor, contacts: torch.Tensor, targets: GuidanceTargets,
          weights: GuidanceWeights, iters: int, *, lambda_initial: float = 1e-3,
          fixed: torch.Tensor | None = None, R_init: torch.Tensor | None = None,
          solver: str = "banded", solve_frames: int = 128,
          return_info: bool = False) -> torch.Tensor | tuple[torch.Tensor, dict]:
    """`iters` LM iterations on R_local (T, 21, 3, 3) (rotation matrices) with contacts (T, 21)
    from the prediction; frames where `fixed` (T,) bool is True are held. The prior terms pull
    towards `R_init` (default: R_local itself). `solver`, `solve_frames`: the linear solve of
    each step (`GuidanceConfig`). Returns the new R_local (and, with `return_info`,
    {"cost": [start, end], "accepted": n, "lambda": final})."""
    if solver not in ("banded", "block_jacobi"):
        raise ValueError(f"solver must be 'banded' or 'block_jacobi', got {solver!r}")
    T = int(R_local.shape[0])
    if T != len(targets) or contacts.shape[0] != T:
        raise ValueError(f"R_local has {T} frames, targets {len(targets)}, "
                         f"contacts {contacts.shape[0]}")
    R = R_local.detach()
    ctx = _Context(R if R_init is None else R_init.detach(), contacts.detach(), targets, weights)
    info: dict[str, Any] = {"cost": [], "accepted": 0}
    lam = float(lambda_initial)
    dev, dt = R.device, R.dtype
    free = None if fixed is None else (~fixed.bool()).to(dt)
    vidx = _VAR_IDX.to(dev)
    with torch.no_grad():
        terms = residual_terms(R, ctx, jac=True)
        cost = _cost(terms)
        info["cost"].append(float(cost))
        for it in range(iters):
            try:
                sol = _solve_step(terms, T, lam, free, solver=solver, solve_frames=solve_frames,
                                  dt=dt, dev=dev, phase=(it % 2) * (int(solve_frames) // 2))
            except FloatingPointError:
                lam = min(lam * 10.0, 1e6)
                continue
            step = torch.zeros(T, 21, 3, dtype=dt, device=dev)
            step[:, vidx] = sol.reshape(T, -1, 3)
            R_new = R @ so3_exp(step)
            new_terms = residual_terms(R_new, ctx, jac=it < iters - 1)   # none after the last
            new_cost = _cost(new_terms)
            if bool(torch.isfinite(new_cost)) and float(new_cost) <= float(cost):
                R, terms, cost = R_new, new_terms, new_cost
                lam = max(lam / 3.0, 1e-5)
                info["accepted"] += 1
            else:
                lam = min(lam * 4.0, 1e6)
        info["cost"].append(float(cost))
        info["lambda"] = lam
    return (R, info) if return_info else R


def guide_sequence(R_local: torch.Tensor, contacts: torch.Tensor, targets: GuidanceTargets,
                   config: GuidanceConfig, iters: int, *, R_init: torch.Tensor | None = None
                   ) -> torch.Tensor:
    """`guide` over a take of any length: chunks of `config.chunk_frames` frames solved one
    after another (memory). Each chunk also re-solves the last `overlap` (chunk/8, at most 32)
    frames of the previous one (its result there is dropped) and holds 2 context frames on
    either side fixed. Returns (T, 21, 3, 3)."""
    T = int(R_local.shape[0])
    if iters <= 0 or T == 0:
        return R_local
    chunk = max(int(config.chunk_frames), 8)
    overlap = min(32, chunk // 8)
    halo = 2
    out = R_local.detach().clone()
    init = out.clone() if R_init is None else R_init.detach()
    for a in range(0, T, chunk):
        b = min(a + chunk, T)
        a0 = max(a - overlap, 0)
        lo, hi = max(a0 - halo, 0), min(b + halo, T)
        fixed = torch.zeros(hi - lo, dtype=torch.bool, device=out.device)
        fixed[: a0 - lo] = True
        fixed[b - lo:] = True
        sol = guide(out[lo:hi], contacts[lo:hi], targets.slice(lo, hi), config.weights, iters,
                    lambda_initial=config.lambda_initial, fixed=fixed if fixed.any() else None,
                    R_init=init[lo:hi], solver=config.solver, solve_frames=config.solve_frames)
        out[a:b] = sol[a - lo: b - lo]
    return out
