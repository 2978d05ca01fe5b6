"""Fit roshi's body model to a mocap skeleton's joint positions (ground truth for real takes).

Input: `joints` (T, 22, 3) metres in a Z-up world, SMPL joint order (e.g.
`evaluation.motive.read_motive_csv(...).joints_world`), NaN where a joint is missing. Output
(`BodyFit`): the body model's joints (T, 22, 3) by forward kinematics (`body.fk`), local joint
rotations (T, 21) in the SMPL convention, the root (pelvis) pose (T, 7), the fitted `Skeleton`
and the residual per joint and frame.

The body model: the default skeleton (`body.skeleton.default_skeleton`, anthropometric template
directions) with
    offsets[j] = s * exp(l[j]) * L0[j] * d0[j] + delta[j]
(global scale s, per-bone log length factor l, template bone length L0 and direction d0, and a
small offset correction delta; l and delta are left/right symmetric by default, delta mirrored in
x). With an SMPL-H model (`body.smplh.SmplhModel`) the offsets come from its shape instead:
`offsets(betas)` is exactly linear in the 16 betas (`J_regressor @ (v_template + shapedirs @
betas)`), and the betas are fitted.

Optimisation (torch, rotations in the 6D representation), staged as the RoSHI paper fits SMPL to
its OptiTrack skeleton; each stage runs Adam (learning rate decaying exponentially to 1 %) and
then L-BFGS (strong Wolfe line search) for sub-millimetre convergence:
0. analytic start: bone lengths from the median measured lengths; per frame the pelvis and
   spine3 rotations by Kabsch on their children, every other joint the smallest rotation (swing)
   of its template bone onto the observed one, leaves (feet, head, wrists) identity;
1. skeleton: global scale, bone lengths (or betas), offset corrections and the root, on up to
   `stage1_frames` frames spread over the take (their joint rotations free too);
2. pose: every frame's joint rotations and root, skeleton fixed (analytic start redone with the
   stage-1 skeleton), in chunks of `chunk_frames` frames;
3. refine: the same plus a smoothness term on the joint accelerations (which also bridges
   frames where mocap joints are missing).
Losses (centimetre units): mean squared joint distance over the observed joints; a small pull of
the skeleton parameters towards the template (l, delta, betas) and of the local rotations towards
the start (unobservable twists stay put). The leaves' own rotations move no joint and stay
identity.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from roshi_engine.body import topology as smpl
from roshi_engine.body.fk import forward_kinematics, local_to_global
from roshi_engine.body.skeleton import TEMPLATE_HEIGHT_M, Skeleton, default_skeleton
from roshi_engine.geometry import torch_so3
from roshi_engine.geometry.so3 import matrix_to_quat

__all__ = ["BodyFitConfig", "BodyFit", "initial_rotations", "fit_body", "FOOT_JOINT_HEIGHT_M",
           "OptitrackImport", "import_optitrack"]

_LEAVES = (smpl.LEFT_FOOT, smpl.RIGHT_FOOT, smpl.HEAD, smpl.LEFT_WRIST, smpl.RIGHT_WRIST)
_PARENTS = np.array(smpl.PARENTS)
_MIRROR = np.array(smpl.MIRROR)
_XFLIP = np.array([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class BodyFitConfig:
    """Parameters of `fit_body`."""

    height_m: float | None = None
    """Subject height (m): the template's start scale and the skeleton's `height_m`/CPF; None:
    estimated from the measured bone lengths."""
    iterations: tuple[int, int, int] = (100, 20, 0)
    """Adam iterations of stages 1, 2, 3 (stage 3 starts from a converged stage 2, where Adam's
    first steps would only move away: L-BFGS alone refines it)."""
    learning_rate: tuple[float, float, float] = (3e-3, 2e-3, 1e-3)
    """Initial Adam learning rate of each stage (decays to 1 % of it), the same for every
    parameter: 6D rotation entries, root translation (m), log bone lengths, offset corrections
    (m) and betas. Small, because the analytic start is already close: Adam's first steps move
    every parameter by about the learning rate."""
    polish_iterations: tuple[int, int, int] = (100, 50, 20)
    """L-BFGS iterations (strong Wolfe line search) after each stage's Adam iterations: Adam
    finds the basin, L-BFGS gets to sub-millimetre precision quickly."""
    stage1_frames: int = 200
    """Frames (evenly spread) used to fit the skeleton in stage 1."""
    symmetric: bool = True
    """Tie left and right bone lengths and offset corrections."""
    smooth_weight: float = 1e-3
    """Weight of the joint-acceleration term in stage 3 (cm^2 per cm^2 of data error)."""
    skeleton_weight: float = 1e-5
    """Pull of l, delta (cm) and betas towards zero."""
    rotation_weight: float = 1e-4
    """Pull of the local rotations (6D) towards the analytic start."""
    chunk_frames: int = 1000
    """Stages 2 and 3 run on chunks of this many frames (memory and speed on long takes)."""
    seed: int = 0
    """torch seed (the fit is deterministic on the CPU)."""


@dataclass(frozen=True)
class BodyFit:
    """The body model fitted to a mocap take."""

    joints_world: np.ndarray
    """(T, 22, 3) float64 metres: forward kinematics of the fit."""
    R_local: np.ndarray
    """(T, 21, 3, 3) local rotations of joints 1..21 (SMPL convention)."""
    body_quats: np.ndarray
    """(T, 21, 4) the same as wxyz quaternions."""
    T_world_root: np.ndarray
    """(T, 7) pelvis pose [qw, qx, qy, qz, tx, ty, tz]."""
    R_world_B: np.ndarray
    """(T, 22, 3, 3) global bone rotations."""
    skeleton: Skeleton
    """The fitted skeleton (source "fitted")."""
    residual_cm: np.ndarray
    """(T, 22) distance fit - mocap (cm); NaN where the mocap joint is missing."""
    losses: dict[str, float] = field(default_factory=dict)
    """Final loss of each stage (cm^2)."""

    @property
    def joint_residual_cm(self) -> np.ndarray:
        """(22,) mean residual per joint (cm) over the frames where it was observed."""
        with np.errstate(all="ignore"):
            return np.nanmean(self.residual_cm, axis=0)

    @property
    def mean_residual_cm(self) -> float:
        """Mean residual over every observed joint and frame (cm)."""
        r = self.residual_cm[np.isfinite(self.residual_cm)]
        return float(r.mean()) if r.size else float("nan")


# ----------------------------------------------------------------------------------------------
# analytic start (numpy, batched over frames)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 1e-12, n, 1.0)


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) smallest rotations taking unit vectors a (3,) or (..., 3) onto the directions
    b (..., 3); identity where b is ~0, a half turn about a normal axis where b ~ -a."""
    a = np.broadcast_to(a, b.shape)
    bu = _unit(b)
    axis = np.cross(a, bu)
    s = np.linalg.norm(axis, axis=-1)
    c = np.sum(a * bu, axis=-1)
    k = axis / np.where(s > 1e-9, s, 1.0)[..., None]
    anti = (s <= 1e-9) & (c < 0)
    if anti.any():
        helper = np.where(np.abs(a[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]),
                          np.array([0.0, 0.0, 1.0]))
        k = np.where(anti[..., None], _unit(np.cross(a, helper)), k)
        s = np.where(anti, 0.0, s)
    K = np.zeros(b.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    eye = np.eye(3)
    R = eye + s[..., None, None] * K + (1.0 - c)[..., None, None] * (K @ K)
    degenerate = np.linalg.norm(b, axis=-1) < 1e-9
    return np.where(degenerate[..., None, None], eye, R)


def _kabsch(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations R minimising sum_k |R a_k - b_k|^2; A (K, 3) body-frame vectors,
    B (..., K, 3) observed."""
    H = np.einsum("ki,...kj->...ij", A, B)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(np.swapaxes(Vt, -1, -2) @ np.swapaxes(U, -1, -2)))
    D = np.zeros(H.shape)
    D[..., 0, 0] = D[..., 1, 1] = 1.0
    D[..., 2, 2] = np.where(d == 0, 1.0, d)
    return np.swapaxes(Vt, -1, -2) @ D @ np.swapaxes(U, -1, -2)


def _fill_missing(joints: np.ndarray) -> np.ndarray:
    """Linear interpolation over time of each missing joint coordinate (edges held); a joint
    never observed is put at its parent's position."""
    J = joints.copy()
    T = J.shape[0]
    t = np.arange(T)
    for j in range(smpl.NUM_JOINTS):
        ok = np.isfinite(J[:, j]).all(axis=-1)
        if ok.all():
            continue
        if ok.any():
            for a in range(3):
                J[:, j, a] = np.interp(t, t[ok], J[ok, j, a])
        else:
            J[:, j] = J[:, max(smpl.PARENTS[j], 0)] if j else 0.0
    return J


def initial_rotations(joints: np.ndarray, offsets_m: np.ndarray) -> np.ndarray:
    """(T, 22, 3, 3) global bone rotations R_world_B that point the skeleton's bones along the
    observed ones (module docstring, stage 0). joints: (T, 22, 3) metres, finite; offsets_m:
    (22, 3) the skeleton's rest offsets."""
    P = np.asarray(joints, dtype=np.float64)
    off = np.asarray(offsets_m, dtype=np.float64)
    T = P.shape[0]
    R = np.zeros((T, smpl.NUM_JOINTS, 3, 3))
    for j in range(smpl.NUM_JOINTS):
        kids = smpl.CHILDREN[j]
        parent = np.eye(3) if j == 0 else R[:, smpl.PARENTS[j]]
        if len(kids) >= 2:
            R[:, j] = _kabsch(off[list(kids)], P[:, list(kids)] - P[:, j:j + 1])
        elif len(kids) == 1:
            c = kids[0]
            b_local = np.einsum("tji,tj->ti", parent, P[:, c] - P[:, j])
            R[:, j] = parent @ _swing(_unit(off[c]), b_local)
        else:
            R[:, j] = parent
    return R


# ----------------------------------------------------------------------------------------------
# the model


def _betas_from_lengths(O0: np.ndarray, Ob: np.ndarray, lengths: np.ndarray,
                        iters: int = 20, ridge: float = 1e-4) -> np.ndarray:
    """(16,) betas whose bone lengths |O0[j] + Ob[j] @ betas| best match the measured `lengths`
    (22,) (NaN: unmeasured), by damped Gauss-Newton from zero."""
    ok = np.isfinite(lengths) & (np.arange(len(lengths)) > 0)
    b = np.zeros(Ob.shape[-1])
    if not ok.any():
        return b
    for _ in range(iters):
        o = O0[ok] + Ob[ok] @ b                                      # (n, 3)
        n = np.linalg.norm(o, axis=-1)
        r = n - lengths[ok]
        J = np.einsum("ni,nik->nk", o / np.maximum(n, 1e-9)[:, None], Ob[ok])
        step = np.linalg.solve(J.T @ J + ridge * np.eye(len(b)), J.T @ r)
        b = b - step
        if np.abs(step).max() < 1e-9:
            break
    return b


class _SkeletonModel(torch.nn.Module):
    """offsets(params) (22, 3) torch, the module docstring's parameterisation."""

    def __init__(self, base: Skeleton, lengths: np.ndarray | None, symmetric: bool,
                 smplh: Any | None) -> None:
        super().__init__()
        self.symmetric = symmetric
        dt = torch.float64
        if smplh is not None:
            J0 = smplh.joints_rest(np.zeros(16))
            basis = np.stack([smplh.joints_rest(np.eye(16)[k]) - J0 for k in range(16)], axis=-1)
            O0 = np.zeros((smpl.NUM_JOINTS, 3))
            Ob = np.zeros((smpl.NUM_JOINTS, 3, 16))
            for j in range(1, smpl.NUM_JOINTS):
                O0[j] = J0[j] - J0[smpl.PARENTS[j]]
                Ob[j] = basis[j] - basis[smpl.PARENTS[j]]
            self.register_buffer("O0", torch.tensor(O0, dtype=dt))
            self.register_buffer("Ob", torch.tensor(Ob, dtype=dt))
            # betas / 10: a unit step then moves joints by centimetres, like the other parameters
            b0 = np.zeros(16) if lengths is None else _betas_from_lengths(O0, Ob, lengths)
            self.betas_10 = torch.nn.Parameter(torch.tensor(b0 / 10.0, dtype=dt))
            self.kind = "smplh"
            return
        self.kind = "template"
        L0 = np.linalg.norm(base.offsets_m, axis=-1)
        d0 = base.offsets_m / np.where(L0 > 0, L0, 1.0)[:, None]
        self.register_buffer("L0", torch.tensor(L0, dtype=dt))
        self.register_buffer("d0", torch.tensor(d0, dtype=dt))
        s0, l0 = 1.0, np.zeros(smpl.NUM_JOINTS)
        if lengths is not None:
            ok = (L0 > 1e-6) & np.isfinite(lengths) & (lengths > 1e-4)
            s0 = float(np.median(lengths[ok] / L0[ok])) if ok.any() else 1.0
            l0 = np.where(ok, np.log(np.where(ok, lengths, 1.0) / (s0 * np.where(L0 > 0, L0, 1.0))),
                          0.0)
            if symmetric:
                l0 = 0.5 * (l0 + l0[_MIRROR])
        self.log_s = torch.nn.Parameter(torch.tensor(np.log(s0), dtype=dt))
        self.l = torch.nn.Parameter(torch.tensor(l0, dtype=dt))
        self.delta = torch.nn.Parameter(torch.zeros((smpl.NUM_JOINTS, 3), dtype=dt))
        self.register_buffer("mirror", torch.tensor(_MIRROR))
        self.register_buffer("xflip", torch.tensor(_XFLIP, dtype=dt))

    @property
    def betas(self) -> torch.Tensor:
        """(16,) SMPL-H betas (smplh kind only)."""
        return 10.0 * self.betas_10

    def _sym(self) -> tuple[torch.Tensor, torch.Tensor]:
        if not self.symmetric:
            return self.l, self.delta
        return (0.5 * (self.l + self.l[self.mirror]),
                0.5 * (self.delta + self.delta[self.mirror] * self.xflip))

    def offsets(self) -> torch.Tensor:
        if self.kind == "smplh":
            return self.O0 + self.Ob @ self.betas
        l, d = self._sym()
        off = torch.exp(self.log_s) * torch.exp(l)[:, None] * self.L0[:, None] * self.d0 + d
        return torch.cat([torch.zeros_like(off[:1]), off[1:]], dim=0)

    def penalty(self) -> torch.Tensor:
        """Pull towards the template (cm units for the offsets)."""
        if self.kind == "smplh":
            return (self.betas ** 2).sum()
        l, d = self._sym()
        return (l[1:] ** 2).sum() + ((100.0 * d[1:]) ** 2).sum()


def _decay(opt: torch.optim.Optimizer, lr0: float, i: int, n: int) -> None:
    lr = lr0 * 0.01 ** (i / max(n - 1, 1))
    for g in opt.param_groups:
        g["lr"] = lr


_FREE = np.array([j for j in range(1, smpl.NUM_JOINTS) if j not in _LEAVES]) - 1
"""Indices into R_local (joints 1..21) whose rotation moves some joint."""


def _run(model: _SkeletonModel, targets: torch.Tensor, mask: torch.Tensor, R0_global: np.ndarray,
         *, fit_skeleton: bool, smooth: float, iters: int, lr: float, cfg: BodyFitConfig,
         progress: Callable[[str, int, float], None] | None, stage: str,
         t0: torch.Tensor | None = None, polish: int = 0
         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, float]:
    """One stage over the frames of `targets` (T, 22, 3) / `mask` (T, 22), from the global
    rotations R0_global (T, 22, 3, 3) and root translation t0 (default: the mocap pelvis); the
    joint rotations and root are always free, the skeleton when `fit_skeleton`.
    Returns (R_world_root, t_world_root, R_local, final loss)."""
    dt = torch.float64
    Rg = torch.tensor(R0_global, dtype=dt)
    R_loc0 = Rg[:, _PARENTS[1:]].transpose(-1, -2) @ Rg[:, 1:]
    x_root = torch.nn.Parameter(torch_so3.matrix_to_rot6d(Rg[:, 0]).clone())
    t_root = torch.nn.Parameter((targets[:, 0] if t0 is None else t0).clone())
    x_loc0 = torch_so3.matrix_to_rot6d(R_loc0[:, _FREE]).clone()
    x_loc = torch.nn.Parameter(x_loc0.clone())
    eye = torch.eye(3, dtype=dt).expand(R_loc0.shape[0], 21, 3, 3)
    params: list[torch.nn.Parameter] = [x_root, t_root, x_loc]
    if fit_skeleton:
        params += list(model.parameters())
    opt = torch.optim.Adam(params, lr=lr)
    w = mask.to(dt)
    n_obs = w.sum().clamp_min(1.0)
    loss_val = float("nan")
    fixed_offsets = None if fit_skeleton else model.offsets().detach()

    def forward() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        R_root = torch_so3.rot6d_to_matrix(x_root)
        R_loc = eye.clone()
        R_loc[:, _FREE] = torch_so3.rot6d_to_matrix(x_loc)
        off = model.offsets() if fixed_offsets is None else fixed_offsets
        J, _ = forward_kinematics(R_root, t_root, R_loc, off)
        return J, R_root, R_loc

    def objective() -> torch.Tensor:
        J, _, _ = forward()
        d2 = ((100.0 * (J - targets)) ** 2).sum(-1)                    # (T, 22) cm^2
        loss = (d2 * w).sum() / n_obs
        loss = loss + cfg.rotation_weight * ((x_loc - x_loc0) ** 2).sum(-1).mean()
        if fit_skeleton:
            loss = loss + cfg.skeleton_weight * model.penalty()
        if smooth > 0 and J.shape[0] >= 3:
            acc = 100.0 * (J[2:] - 2.0 * J[1:-1] + J[:-2])
            loss = loss + smooth * (acc ** 2).sum(-1).mean()
        return loss

    for i in range(iters):
        _decay(opt, lr, i, iters)
        opt.zero_grad()
        loss = objective()
        loss.backward()
        opt.step()
        loss_val = float(loss.detach())
        if progress is not None and (i % 25 == 0 or i == iters - 1):
            progress(stage, i, loss_val)
    if polish <= 0 and iters <= 0:
        with torch.no_grad():
            loss_val = float(objective())
    if polish > 0:
        lbfgs = torch.optim.LBFGS(params, lr=1.0, max_iter=polish, history_size=20,
                                  tolerance_grad=1e-12, tolerance_change=1e-14,
                                  line_search_fn="strong_wolfe")

        def closure() -> torch.Tensor:
            lbfgs.zero_grad()
            loss = objective()
            loss.backward()
            return loss

        lbfgs.step(closure)
        with torch.no_grad():
            loss_val = float(objective())
        if progress is not None:
            progress(stage, iters + polish, loss_val)
    with torch.no_grad():
        _, R_root, R_loc = forward()
    return R_root.detach(), t_root.detach().clone(), R_loc.detach(), loss_val


def _chunks(T: int, size: int) -> list[tuple[int, int]]:
    """[start, stop) ranges of at most `size` frames (the last one merged when short)."""
    size = max(int(size), 3)
    edges = list(range(0, T, size)) + [T]
    if len(edges) > 2 and edges[-1] - edges[-2] < size // 2:
        edges.pop(-2)
    return list(zip(edges[:-1], edges[1:]))


def fit_body(joints: np.ndarray, config: BodyFitConfig = BodyFitConfig(), *,
             smplh: Any | None = None,
             progress: Callable[[str, int, float], None] | None = None) -> BodyFit:
    """Fit the body model to mocap joints (module docstring).

    joints: (T, 22, 3) metres, Z-up world, SMPL order; NaN marks a missing joint. smplh: an
    `SmplhModel` whose betas are fitted instead of the template's bone lengths.
    progress(stage, iteration, loss) is called every 25 iterations ("skeleton", "pose",
    "refine"; the last two once per chunk of `config.chunk_frames` frames). Deterministic for a
    given input and config (CPU torch). ValueError for a bad shape or no observed joint.
    """
    P = np.asarray(joints, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (smpl.NUM_JOINTS, 3) or P.shape[0] == 0:
        raise ValueError(f"joints must be (T, 22, 3) with T >= 1, got {P.shape}")
    observed = np.isfinite(P).all(axis=-1)
    if not observed.any():
        raise ValueError("no joint is observed in any frame")
    torch.manual_seed(config.seed)
    T = P.shape[0]
    filled = _fill_missing(P)

    # Measured bone lengths (median over frames where both ends are observed).
    par = _PARENTS[1:]
    both = observed[:, 1:] & observed[:, par]
    seg = np.linalg.norm(np.nan_to_num(P[:, 1:] - P[:, par]), axis=-1)
    lengths = np.full(smpl.NUM_JOINTS, np.nan)
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        lengths[1:] = np.nanmedian(np.where(both, seg, np.nan), axis=0)
    base = default_skeleton(config.height_m if config.height_m is not None else TEMPLATE_HEIGHT_M)
    model = _SkeletonModel(base, lengths, config.symmetric, smplh)

    targets_all = torch.tensor(np.nan_to_num(P), dtype=torch.float64)
    mask_all = torch.tensor(observed)
    losses: dict[str, float] = {}

    # Stage 1: skeleton + root (+ the subset's rotations) on frames spread over the take.
    n1 = min(T, max(1, config.stage1_frames))
    sub = np.unique(np.linspace(0, T - 1, n1).round().astype(np.int64))
    with torch.no_grad():
        off0 = model.offsets().numpy()
    R0 = initial_rotations(filled[sub], off0)
    *_, losses["skeleton"] = _run(
        model, targets_all[sub], mask_all[sub], R0, fit_skeleton=True, smooth=0.0,
        iters=config.iterations[0], lr=config.learning_rate[0], cfg=config, progress=progress,
        stage="skeleton", polish=config.polish_iterations[0])
    for p in model.parameters():
        p.requires_grad_(False)

    # Stages 2 and 3 per chunk of frames, skeleton fixed.
    with torch.no_grad():
        off1 = model.offsets()
    R_root = torch.zeros((T, 3, 3), dtype=torch.float64)
    t_root = torch.zeros((T, 3), dtype=torch.float64)
    R_loc = torch.zeros((T, 21, 3, 3), dtype=torch.float64)
    pose_loss, refine_loss = [], []
    for a, b in _chunks(T, config.chunk_frames):
        R1 = initial_rotations(filled[a:b], off1.numpy())
        Rr, tr, Rl, l2 = _run(model, targets_all[a:b], mask_all[a:b], R1, fit_skeleton=False,
                              smooth=0.0, iters=config.iterations[1], lr=config.learning_rate[1],
                              cfg=config, progress=progress, stage="pose",
                              polish=config.polish_iterations[1])
        Rg = local_to_global(Rr, Rl)
        Rr, tr, Rl, l3 = _run(model, targets_all[a:b], mask_all[a:b], Rg.numpy(),
                              fit_skeleton=False, smooth=config.smooth_weight,
                              iters=config.iterations[2], lr=config.learning_rate[2], cfg=config,
                              progress=progress, stage="refine", t0=tr,
                              polish=config.polish_iterations[2])
        R_root[a:b], t_root[a:b], R_loc[a:b] = Rr, tr, Rl
        pose_loss.append(l2 * (b - a))
        refine_loss.append(l3 * (b - a))
    losses["pose"] = float(sum(pose_loss) / T)
    losses["refine"] = float(sum(refine_loss) / T)

    with torch.no_grad():
        J, R_world_B = forward_kinematics(R_root, t_root, R_loc, off1)
    Jn = J.numpy()
    resid = np.where(observed, 100.0 * np.linalg.norm(np.nan_to_num(Jn - P), axis=-1), np.nan)
    offsets = off1.numpy()
    if smplh is not None:
        sk = smplh.skeleton(model.betas.detach().numpy())
        skeleton = Skeleton(offsets_m=offsets, betas=sk.betas, T_head_cpf=sk.T_head_cpf,
                            height_m=sk.height_m if config.height_m is None else config.height_m,
                            source="fitted")
    else:
        height = (float(config.height_m) if config.height_m is not None
                  else float(np.exp(model.log_s.detach().numpy()) * base.height_m))
        T_head_cpf = base.T_head_cpf.copy()
        T_head_cpf[4:] *= height / base.height_m
        skeleton = Skeleton(offsets_m=offsets, T_head_cpf=T_head_cpf, height_m=height,
                            source="fitted")
    R_loc_np, R_root_np = R_loc.numpy(), R_root.numpy()
    T_world_root = np.concatenate([matrix_to_quat(R_root_np), t_root.numpy()], axis=-1)
    return BodyFit(joints_world=Jn, R_local=R_loc_np, body_quats=matrix_to_quat(R_loc_np),
                   T_world_root=T_world_root, R_world_B=R_world_B.numpy(), skeleton=skeleton,
                   residual_cm=resid, losses=losses)


# ----------------------------------------------------------------------------------------------
# `roshi import optitrack`: a real take's ground truth


FOOT_JOINT_HEIGHT_M = 0.04
"""Height (m) of the lowest foot-joint centres above the floor in a planted frame (as
`motion_source.TOE_HEIGHT_M`): floor_z = 5th percentile of the per-frame lowest ankle/foot joint
minus this."""


@dataclass(frozen=True)
class OptitrackImport:
    """What `import_optitrack` wrote."""

    gt_path: Path
    csv_path: Path
    frames: int
    fps: float
    start_utc_ns: int
    duration_s: float
    fit: BodyFit
    skeleton_name: str
    units: str
    up_axis: str
    synthesized_joints: tuple[str, ...]
    notes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        jr = self.fit.joint_residual_cm
        return {"gt": str(self.gt_path), "csv": str(self.csv_path), "frames": self.frames,
                "fps": self.fps, "start_utc_ns": self.start_utc_ns, "duration_s": self.duration_s,
                "skeleton": self.skeleton_name, "units": self.units, "up_axis": self.up_axis,
                "synthesized_joints": list(self.synthesized_joints),
                "mean_residual_cm": _finite(self.fit.mean_residual_cm),
                "max_joint_residual_cm": _finite(np.nanmax(jr) if np.isfinite(jr).any()
                                                 else float("nan")),
                "height_m": self.fit.skeleton.height_m, "losses": self.fit.losses,
                "notes": list(self.notes)}

    def lines(self) -> list[str]:
        from roshi_engine.body.topology import JOINT_NAMES
        jr = self.fit.joint_residual_cm
        worst = int(np.nanargmax(jr)) if np.isfinite(jr).any() else 0
        out = [f"OptiTrack take {self.csv_path}: skeleton {self.skeleton_name!r}, {self.frames} "
               f"frames at {self.fps:g} Hz ({self.duration_s:.1f} s), units {self.units}, "
               f"{self.up_axis.upper()}-up",
               f"body fit: height {self.fit.skeleton.height_m:.2f} m, mean residual "
               f"{self.fit.mean_residual_cm:.2f} cm (worst joint {JOINT_NAMES[worst]} "
               f"{jr[worst]:.2f} cm)"]
        out += [f"note: {n}" for n in self.notes]
        out.append(f"ground truth: {self.gt_path}")
        return out


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _resample_indices(t_ns: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the frames nearest a regular grid at `rate_hz` from the first frame."""
    if len(t_ns) == 0:
        return np.zeros(0, dtype=np.int64)
    step = 1e9 / rate_hz
    n = int(np.floor((t_ns[-1] - t_ns[0]) / step)) + 1
    grid = t_ns[0] + np.round(np.arange(n) * step).astype(np.int64)
    hi = np.clip(np.searchsorted(t_ns, grid), 0, len(t_ns) - 1)
    lo = np.clip(hi - 1, 0, len(t_ns) - 1)
    pick = np.where(np.abs(t_ns[lo] - grid) <= np.abs(t_ns[hi] - grid), lo, hi)
    return np.unique(pick)


def import_optitrack(csv_path: str | Path, session_dir: str | Path, *,
                     height_m: float | None = None, skeleton: str | None = None,
                     units: str = "auto", up_axis: str = "auto", timezone: str = "local",
                     start_utc: str | None = None, offset_s: float = 0.0,
                     rate_hz: float | None = None, calibration_end: str | None = None,
                     smplh_path: str | Path | None = None, force: bool = False,
                     config: BodyFitConfig | None = None,
                     progress: Callable[[str, int, float], None] | None = None
                     ) -> OptitrackImport:
    """`roshi import optitrack CSV --session S`: read a Motive skeleton export
    (`evaluation.motive.read_motive_csv`), fit the body model to it (`fit_body`) and write
    `S/gt.npz` with the keys of `evaluation.synth.GT_KEYS`, in the mocap world (Z up; metadata
    "world": "mocap", so `roshi eval` aligns predictions by yaw + translation), plus
    `fit_residual_cm` (22,). R_B_S and R_Wi_W are unknown for a real take (NaN).

    rate_hz: keep the frames nearest a grid at this rate (None: every frame); calibration_end:
    seconds from the first frame or an ISO-8601 UTC time before which frames are not scored
    (default: none excluded). Raises `InputFileError`/`RoshiError` (one line) for bad input or an
    existing gt.npz without `force`."""
    from roshi_engine.errors import InputFileError, RoshiError
    from roshi_engine.evaluation.motive import read_motive_csv
    from roshi_engine.evaluation.synth import GT_NAME, write_gt

    session = Path(session_dir)
    gt_path = session / GT_NAME
    if gt_path.exists() and not force:
        raise InputFileError("already exists", path=gt_path, hint="pass --force to replace it")
    if height_m is not None and not 0.5 < float(height_m) < 2.6:
        raise RoshiError(f"{height_m} m is not a human height", field="--height")
    if rate_hz is not None and not (np.isfinite(rate_hz) and rate_hz > 0):
        raise RoshiError("must be > 0", field="--rate-hz")
    take = read_motive_csv(csv_path, skeleton=skeleton, units=units,  # type: ignore[arg-type]
                           up_axis=up_axis, timezone=timezone,  # type: ignore[arg-type]
                           start_utc=start_utc, offset_s=offset_s)
    if take.num_frames < 2:
        raise InputFileError("has fewer than 2 frames", path=csv_path, field="data")
    idx = (np.arange(take.num_frames) if rate_hz is None
           else _resample_indices(take.t_utc_ns, float(rate_hz)))
    fps = float(take.fps if rate_hz is None else rate_hz)
    t_ns = take.t_utc_ns[idx]
    joints = take.joints_world[idx]
    notes: list[str] = []
    if not (session / "session.json").is_file():
        notes.append(f"{session} is not a roshi session yet: record or import the take there "
                     "before running pose methods on it")
    smplh = None
    if smplh_path is not None:
        from roshi_engine.body.smplh import SmplhModel
        smplh = SmplhModel.load(smplh_path)
    cfg = config or BodyFitConfig(height_m=height_m)
    if config is not None and height_m is not None:
        from dataclasses import replace
        cfg = replace(config, height_m=height_m)
    try:
        fit = fit_body(joints, cfg, smplh=smplh, progress=progress)
    except ValueError as e:
        raise InputFileError(f"cannot fit the body model ({e})", path=csv_path) from None

    cal_ns = int(t_ns[0])
    if calibration_end is not None:
        try:
            cal_ns = int(t_ns[0] + round(float(calibration_end) * 1e9))
        except ValueError:
            from roshi_engine.evaluation.motive import _iso_to_ns  # noqa: PLC2701
            try:
                cal_ns = _iso_to_ns(calibration_end)
            except ValueError:
                raise RoshiError(f"{calibration_end!r} is neither seconds nor an ISO-8601 time",
                                 field="--calibration-end") from None
    feet = fit.joints_world[:, [smpl.LEFT_ANKLE, smpl.RIGHT_ANKLE, smpl.LEFT_FOOT,
                                smpl.RIGHT_FOOT], 2].min(axis=1)
    floor_z = float(np.percentile(feet, 5.0)) - FOOT_JOINT_HEIGHT_M
    meta = {
        "format": "roshi-mocap-gt", "format_version": 1, "world": "mocap",
        "source": {"kind": "optitrack-motive-csv", "path": str(Path(csv_path).resolve()),
                   "skeleton": take.skeleton_name, "bones": list(take.bone_names),
                   "motive": take.metadata, "units": take.units,
                   "units_guessed": take.units_guessed, "up_axis": take.up_axis,
                   "timezone": timezone, "start_utc": start_utc, "offset_s": offset_s,
                   "capture_start_utc_ns": take.capture_start_utc_ns,
                   "start_utc_ns": take.start_utc_ns, "source_fps": take.fps,
                   "synthesized_joints": list(take.synthesized_joints)},
        "fit": {"config": {k: (list(v) if isinstance(v, tuple) else v)
                           for k, v in cfg.__dict__.items()},
                "smplh": None if smplh_path is None else str(smplh_path),
                "losses": fit.losses, "mean_residual_cm": _finite(fit.mean_residual_cm)},
        "skeleton": fit.skeleton.to_dict(),
        "calibration_end_ns": cal_ns,
    }
    session.mkdir(parents=True, exist_ok=True)
    arrays = {
        "timestamps_ns": t_ns.astype(np.int64),
        "joints_world": fit.joints_world.astype(np.float32),
        "T_world_root": fit.T_world_root.astype(np.float64),
        "body_quats": fit.body_quats.astype(np.float64),
        "scored_joints": np.ones(smpl.NUM_JOINTS, dtype=bool),
        "fps": np.float64(fps),
        "R_B_S": np.full((9, 3, 3), np.nan),
        "R_Wi_W": np.full((9, 3, 3), np.nan),
        "calibration_end_ns": np.int64(cal_ns),
        "floor_z": np.float64(floor_z),
        "metadata": np.array(json.dumps(meta, allow_nan=False, default=_json_default)),
        "fit_residual_cm": fit.joint_residual_cm.astype(np.float64),
    }
    write_gt(gt_path, arrays)
    return OptitrackImport(gt_path=gt_path, csv_path=Path(csv_path), frames=len(t_ns), fps=fps,
                           start_utc_ns=int(t_ns[0]), duration_s=float((t_ns[-1] - t_ns[0]) / 1e9),
                           fit=fit, skeleton_name=take.skeleton_name, units=take.units,
                           up_axis=take.up_axis, synthesized_joints=take.synthesized_joints,
                           notes=tuple(notes))


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        v = x.item()
        return None if isinstance(v, float) and not np.isfinite(v) else v
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)
