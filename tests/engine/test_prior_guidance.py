"""Guidance between diffusion steps: analytic Jacobians against autograd, and every constraint's
residual going down on a synthetic take (known motion, IMU bones from it, a perturbed start)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roshi_engine.body import fk
from roshi_engine.body.topology import (HEAD, LEFT_ANKLE, LEFT_KNEE, PELVIS, SPINE1,
                                        chain_to_root)
from roshi_engine.geometry.torch_so3 import geodesic_angle, so3_exp
from roshi_engine.pose.prior import guidance as G
from roshi_engine.pose.synthetic import synthetic_pose_take

torch.set_num_threads(1)
TRACKED = (1, 2, 4, 5, 16, 17, 18, 19)


@pytest.fixture(scope="module")
def take():
    return synthetic_pose_take(seconds=2.0, seed=3, imu_noise_deg=0.0, outlier_fraction=0.0,
                               head_pos_noise_m=0.0, head_rot_noise_deg=0.0, gaps=False)


def _targets(tk, dtype=torch.float64, bone_valid=None, R_world_B=None):
    inp = tk.inputs
    Tc = fk.cpf_pose(tk.R_world_B, tk.joints_world, inp.skeleton.T_head_cpf)
    return G.make_targets(Tc, inp.skeleton, inp.floor_z,
                          R_world_B=tk.R_world_B[:, list(G.SEGMENT_JOINTS)] if R_world_B is None
                          else R_world_B, bone_valid=bone_valid, dtype=dtype)


def _perturbed(tk, amp=0.3, seed=0, dtype=torch.float64):
    """The true local rotations times a smooth (in time) error on every joint."""
    rng = np.random.default_rng(seed)
    T = tk.R_local.shape[0]
    t = np.arange(T)[:, None, None] / 30.0
    rv = amp * rng.uniform(0.3, 1.0, (1, 21, 3)) * np.sin(2 * np.pi * 0.4 * t
                                                          + rng.uniform(0, 6, (1, 21, 3)))
    return torch.as_tensor(tk.R_local, dtype=dtype) @ so3_exp(torch.as_tensor(rv, dtype=dtype))


def _true_contacts(tk) -> torch.Tensor:
    v = np.linalg.norm(np.gradient(tk.joints_world, axis=0), axis=-1) * 30.0   # m/s
    c = (v < 0.15).astype(np.float64)
    return torch.as_tensor(c[:, 1:])


def _bone_err_deg(R_local, tk, joints=TRACKED) -> float:
    tg = _targets(tk)
    _, W = G._fk(R_local, tg)
    W_true = torch.as_tensor(tk.R_world_B, dtype=R_local.dtype)
    return float(torch.rad2deg(geodesic_angle(W[:, list(joints)], W_true[:, list(joints)])).mean())


def test_influence_signs() -> None:
    S = G.influence_signs()
    assert S.shape == (21, 22)
    # a knee perturbation moves the shin and foot, nothing above
    assert S[LEFT_KNEE - 1, LEFT_ANKLE] == 1 and S[LEFT_KNEE - 1, PELVIS] == 0
    # a spine perturbation turns the body under the (fixed) head
    assert S[SPINE1 - 1, PELVIS] == -1 and S[SPINE1 - 1, HEAD] == 0
    for j in G.HEAD_CHAIN:
        assert S[j - 1, HEAD] == 0 and S[j - 1, LEFT_ANKLE] == -1
    for j in range(1, 22):
        for k in range(22):
            inside = j in chain_to_root(k)
            assert S[j - 1, k] == ((0 if inside else -1) if j in G.HEAD_CHAIN else int(inside))


def _full_jacobian(term, T):
    n = term.r.shape[0]
    m = term.r[0].numel()
    out = torch.zeros(n, m, T, 21, 3, dtype=torch.float64)
    ar = torch.arange(n)
    for i, J in enumerate(term.jac):
        if term.per_joint:
            for q, j in enumerate(G.VAR_JOINTS):
                B = torch.eye(3, dtype=torch.float64).expand(n, 3, 3) if J is None else J[:, q]
                out[ar, q * 3:(q + 1) * 3, ar + i, j - 1] += term.weight * B
        else:
            a, b = G._BLOCKS[term.block]
            for q, j in enumerate(G.VAR_JOINTS[a:b]):
                out[ar, :, ar + i, j - 1] += J[:, :, 3 * q:3 * q + 3]
    return out.reshape(n, m, T * 63)


def test_jacobians_match_autograd(take) -> None:
    T = 5
    rng = np.random.default_rng(1)
    tg = _targets(take).slice(10, 10 + T)
    tg = G.GuidanceTargets(**{**tg.__dict__, "floor_z": float(take.joints_world[:, 7:12, 2].max())})
    valid = torch.as_tensor(rng.random((T, 9)) > 0.2, dtype=torch.float64)
    tg = G.GuidanceTargets(**{**tg.__dict__, "bone_valid": valid})
    w = G.GuidanceWeights(imu_local=2, imu_chain=3, imu_delta=4, imu_pelvis=5, imu_thigh=6)
    R0 = _perturbed(take, amp=0.4)[10:10 + T]
    R = R0 @ so3_exp(torch.as_tensor(rng.normal(0, 0.02, (T, 21, 3))))
    ctx = G._Context(R0, torch.rand(T, 21, dtype=torch.float64), tg, w)
    terms = G.residual_terms(R, ctx, jac=True)
    names = {t.name for t in terms}
    assert {"prior_rot", "rot_smooth", "vel_smooth", "delta_smooth", "prior_pos", "skate",
            "floor", "imu_rel", "imu_delta", "imu_world"} <= names
    for idx, term in enumerate(terms):
        def f(d, idx=idx, n=term.r.shape[0]):
            Rn = R @ so3_exp(d.reshape(T, 21, 3))
            return G.residual_terms(Rn, ctx, jac=False)[idx].r.reshape(n, -1)
        Ja = torch.autograd.functional.jacobian(f, torch.zeros(T * 63, dtype=torch.float64))
        Jm = _full_jacobian(term, T)
        scale = float(Ja.abs().max())
        assert scale > 0, term.name
        err = float((Ja - Jm).abs().max())
        if term.per_joint:   # log's Jacobian taken as identity: close for small residuals
            assert err < 0.15 * scale, (term.name, err, scale)
        else:                # exact
            assert err < 1e-9 * max(scale, 1.0), (term.name, err, scale)


def _band_matrix(H0, H1):
    T, n, _ = H0.shape
    M = torch.zeros(T * n, T * n, dtype=H0.dtype)
    for t in range(T):
        M[t * n:(t + 1) * n, t * n:(t + 1) * n] = H0[t]
        if t < T - 1:
            M[t * n:(t + 1) * n, (t + 1) * n:(t + 2) * n] = H1[t]
            M[(t + 1) * n:(t + 2) * n, t * n:(t + 1) * n] = H1[t].T
    return M


def test_normal_equations_gradient_and_banded_majoriser(take) -> None:
    T = 5
    tg = _targets(take).slice(0, T)
    R = _perturbed(take)[:T]
    vi = [j - 1 for j in G.VAR_JOINTS]
    cut_mask = torch.tensor([0, 0, 1, 1, 0], dtype=torch.bool)
    for vel, cut in ((0.0, None), (5.0, None), (5.0, cut_mask)):
        w = G.GuidanceWeights(vel_smooth=vel, imu_local=2, imu_chain=3, imu_delta=4, imu_pelvis=5,
                              imu_thigh=6)
        ctx = G._Context(R, torch.rand(T, 21, dtype=torch.float64), tg, w)
        terms = G.residual_terms(R, ctx, jac=True)
        H0, H1, g = G._normal_equations(terms, T, torch.float64, torch.device("cpu"), cut=cut)
        J = torch.cat([_full_jacobian(t, T).reshape(-1, T * 63) for t in terms])
        J = J.reshape(-1, T, 21, 3)[:, :, vi]
        J = J.reshape(J.shape[0], -1)
        r = torch.cat([t.r.reshape(-1) for t in terms])
        assert torch.allclose(g.reshape(-1), J.T @ r, atol=1e-8 * float(g.abs().max()))
        exact = J.T @ J
        band = _band_matrix(H0, H1)
        gap = torch.linalg.eigvalsh(band - exact)
        scale = float(exact.abs().max())
        assert float(gap.min()) > -1e-9 * scale               # a majoriser
        if vel == 0 and cut is None:
            assert torch.allclose(band, exact, atol=1e-9 * scale)   # exact when nothing is cut
    # the gradient of the dense terms is the exact gradient of the cost
    w = G.GuidanceWeights(prior_rot=0, rot_smooth=0, delta_smooth=0, vel_smooth=0, imu_local=2,
                          imu_chain=3, imu_delta=4, imu_pelvis=5, imu_thigh=6)
    ctx = G._Context(R, torch.rand(T, 21, dtype=torch.float64), tg, w)
    _, _, g = G._normal_equations(G.residual_terms(R, ctx), T, torch.float64, torch.device("cpu"))

    def cost(d):
        Rn = R @ so3_exp(d.reshape(T, 21, 3))
        return G._cost(G.residual_terms(Rn, ctx, jac=False))
    ga = torch.autograd.functional.jacobian(cost, torch.zeros(T * 63, dtype=torch.float64)) / 2
    ga = ga.reshape(T, 21, 3)[:, vi].reshape(T, -1)
    assert torch.allclose(g, ga, atol=1e-8 * float(ga.abs().max()))


def test_block_tridiagonal_solve_is_exact() -> None:
    g = torch.Generator().manual_seed(0)
    S, L, n = 3, 6, 4
    A = torch.randn(S, L, n, n, generator=g, dtype=torch.float64)
    A = A @ A.transpose(-1, -2) + 3 * n * torch.eye(n, dtype=torch.float64)
    B = torch.randn(S, L - 1, n, n, generator=g, dtype=torch.float64)
    b = torch.randn(S, L, n, generator=g, dtype=torch.float64)
    x = G.block_tridiagonal_solve(A, B, b)
    for s in range(S):
        M = _band_matrix(A[s], B[s])
        assert torch.allclose(x[s].reshape(-1), torch.linalg.solve(M, b[s].reshape(-1)), atol=1e-10)


def test_roshi_guidance_reduces_every_constraint(take) -> None:
    tg = _targets(take)
    R0 = _perturbed(take)
    contacts = _true_contacts(take)
    w = G.ROSHI_WEIGHTS
    before = G.term_costs(R0, contacts, tg, w)
    R1, info = G.guide(R0, contacts, tg, w, 15, return_info=True)
    after = G.term_costs(R1, contacts, tg, w, R_init=R0)
    assert info["cost"][1] < info["cost"][0]
    for name in ("imu_rel", "imu_delta", "imu_world", "skate"):
        assert before[name] > 0, name
        assert after[name] < 0.4 * before[name], (name, before[name], after[name])
    if before["floor"] > 0:
        assert after["floor"] < 0.5 * before["floor"]
    e0, e1 = _bone_err_deg(R0, take), _bone_err_deg(R1, take)
    assert e1 < 0.4 * e0, (e0, e1)


def test_each_imu_constraint_alone_reduces_its_residual(take) -> None:
    tg = _targets(take)
    R0 = _perturbed(take, seed=5)
    contacts = torch.zeros(R0.shape[0], 21, dtype=torch.float64)
    base = dict(prior_rot=1.0, prior_pos=0.0, rot_smooth=0.0, delta_smooth=0.0, vel_smooth=0.0,
                skate=0.0, floor=0.0)
    for field, name in (("imu_local", "imu_rel"), ("imu_chain", "imu_rel"),
                        ("imu_delta", "imu_delta"), ("imu_pelvis", "imu_world"),
                        ("imu_thigh", "imu_world")):
        w = G.GuidanceWeights(**base, **{field: 5.0})
        before = G.term_costs(R0, contacts, tg, w)[name]
        R1 = G.guide(R0, contacts, tg, w, 8)
        after = G.term_costs(R1, contacts, tg, w, R_init=R0)[name]
        assert after < 0.5 * before, (field, before, after)


def test_egoallo_terms_only_feet_and_floor(take) -> None:
    tg = _targets(take)
    R0 = _perturbed(take, amp=0.4, seed=2)
    contacts = _true_contacts(take)
    tg_high = G.GuidanceTargets(**{**tg.__dict__, "floor_z": tg.floor_z + 0.05})   # feet sink
    w = G.EGOALLO_WEIGHTS
    before = G.term_costs(R0, contacts, tg_high, w)
    assert not any(k.startswith("imu") for k in before)
    R1 = G.guide(R0, contacts, tg_high, w, 10)
    after = G.term_costs(R1, contacts, tg_high, w, R_init=R0)
    assert before["floor"] > 0 and after["floor"] < 0.5 * before["floor"]
    assert after["skate"] < 0.5 * before["skate"]


def test_invalid_imu_samples_drop_out(take) -> None:
    T = take.R_local.shape[0]
    Rb = take.R_world_B[:, list(G.SEGMENT_JOINTS)].copy()
    valid = np.ones((T, 9), bool)
    valid[10:30, 3] = False          # left forearm missing
    valid[40:45, 0] = False          # pelvis missing
    R0 = _perturbed(take, seed=4)
    contacts = _true_contacts(take)
    out = []
    for garbage in (np.nan, 5.0):
        Rg = Rb.copy()
        Rg[~valid] = garbage
        tg = _targets(take, R_world_B=Rg, bone_valid=valid)
        R1 = G.guide(R0, contacts, tg, G.ROSHI_WEIGHTS, 4)
        assert torch.isfinite(R1).all()
        out.append(R1)
    assert torch.equal(out[0], out[1])
    # NaN without a mask is treated as invalid too
    Rg = Rb.copy()
    Rg[~valid] = np.nan
    R2 = G.guide(R0, contacts, _targets(take, R_world_B=Rg), G.ROSHI_WEIGHTS, 4)
    assert torch.allclose(R2, out[0])


def test_fixed_frames_and_slabs(take) -> None:
    tg = _targets(take, dtype=torch.float32)
    R0 = _perturbed(take, dtype=torch.float32)
    contacts = _true_contacts(take).float()
    T = R0.shape[0]
    fixed = torch.zeros(T, dtype=torch.bool)
    fixed[:3] = True
    R1 = G.guide(R0, contacts, tg, G.ROSHI_WEIGHTS, 3, fixed=fixed)
    assert torch.equal(R1[:3], R0[:3]) and not torch.allclose(R1[3:], R0[3:])
    cfg = G.GuidanceConfig(weights=G.ROSHI_WEIGHTS, chunk_frames=32, solve_frames=16)
    Rs = G.guide_sequence(R0, contacts, tg, cfg, 4)            # 2 chunks of 2-3 slabs
    Rw = G.guide_sequence(R0, contacts, tg, cfg.with_(chunk_frames=1024, solve_frames=128), 4)
    Rj = G.guide_sequence(R0, contacts, tg, cfg.with_(solver="block_jacobi"), 4)
    assert Rs.shape == R0.shape and torch.isfinite(Rs).all()
    e0, es, ew, ej = (_bone_err_deg(R.double(), take) for R in (R0, Rs, Rw, Rj))
    assert ew < 0.2 * e0          # one exact banded solve per step
    assert es < 0.5 * e0          # chunks and slabs: couplings majorised at the cuts
    assert ej < e0 and ej > es    # frame by frame: slowest
    assert torch.equal(G.guide_sequence(R0, contacts, tg, cfg, 0), R0)
