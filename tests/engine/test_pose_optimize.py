"""roshi-opt (pose.methods.optimize), its joint limits and contact estimate, on synthetic takes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from roshi_engine.body import fk
from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.body.topology import (JOINT_NAMES, LEFT_ELBOW, LEFT_KNEE, MIRROR, NUM_JOINTS,
                                        RIGHT_ELBOW, RIGHT_KNEE)
from roshi_engine.errors import RoshiError
from roshi_engine.geometry.so3 import (geodesic_distance_matrix, quat_to_matrix, random_quat,
                                       rotvec_to_quat, so3_exp)
from roshi_engine.pose.contacts import (FOOT_JOINTS, estimate_foot_contacts,
                                        foot_rest_heights_m)
from roshi_engine.pose.joint_limits import (JOINT_LIMITS_DEG, LimitPenalty, limit_components,
                                            limit_components_torch, limit_violation_rad)
from roshi_engine.pose.methods import MethodCancelled, MethodConfig, run_method
from roshi_engine.pose.methods import optimize as opt
from roshi_engine.pose.synthetic import synthetic_pose_take

torch.set_num_threads(1)

# small windows so that a short take still has several windows, batches and overlaps
_PARAMS = {"window_frames": 96, "overlap_frames": 16, "windows_per_batch": 2}


def _mpjpe_cm(J: np.ndarray, J_true: np.ndarray) -> float:
    return float(np.linalg.norm(J - J_true, axis=-1).mean() * 100.0)


@pytest.fixture(scope="module")
def take():
    return synthetic_pose_take(12.0, seed=3)


@pytest.fixture(scope="module")
def result(take):
    events: list[tuple[float, str]] = []
    res = run_method("roshi-opt", take.inputs,
                     MethodConfig(params=_PARAMS, progress=lambda f, m: events.append((f, m))))
    return res, events


# --------------------------------------------------------------------------------------------
# joint limits


def test_limit_table_is_mirror_symmetric_and_ordered() -> None:
    lo, hi = JOINT_LIMITS_DEG[:, 0], JOINT_LIMITS_DEG[:, 1]
    assert np.all(lo < hi)
    for j in range(1, NUM_JOINTS):
        m = MIRROR[j]
        np.testing.assert_allclose(lo[j, 0], lo[m, 0])          # x components kept by a mirror
        np.testing.assert_allclose(lo[j, 1:], -hi[m, 1:])       # y, z negated
    assert lo[LEFT_KNEE, 0] == 0.0 and lo[RIGHT_KNEE, 0] == 0.0  # knees: no hyperextension
    assert hi[LEFT_ELBOW, 1] <= 5.0 and lo[RIGHT_ELBOW, 1] >= -5.0


def test_limit_components_numpy_torch_and_fast_penalty_agree() -> None:
    rv = np.random.default_rng(0).normal(0.0, 0.7, (40, 21, 3))
    R = quat_to_matrix(rotvec_to_quat(rv))
    c_np = limit_components(R)
    c_t = limit_components_torch(torch.as_tensor(rv)).numpy()
    np.testing.assert_allclose(c_t, c_np, atol=1e-9)
    q = rotvec_to_quat(rv)
    q = np.where(q[..., :1] < 0, -q, q)
    lp = LimitPenalty(range(1, NUM_JOINTS), dtype=torch.float64)
    r = lp.ratios(torch.as_tensor(q[..., :1]), torch.as_tensor(q[..., 1:])).numpy()
    np.testing.assert_allclose(r, 2.0 * np.tan(c_np / 2.0), atol=1e-9)
    # the fast penalty is zero exactly where the exact components are inside the limits
    pen = lp(torch.as_tensor(q[..., :1]), torch.as_tensor(q[..., 1:])).numpy().sum(-1)
    inside = limit_violation_rad(R).sum(-1) == 0
    assert np.all(pen[inside] == 0) and np.all(pen[~inside] > 0)


def test_knee_hyperextension_and_pure_swings() -> None:
    R = np.broadcast_to(np.eye(3), (3, 21, 3, 3)).copy()
    R[0, LEFT_KNEE - 1] = so3_exp(np.array([np.deg2rad(40.0), 0, 0]))    # flexion
    R[1, LEFT_KNEE - 1] = so3_exp(np.array([np.deg2rad(-10.0), 0, 0]))   # hyperextension
    R[2, LEFT_ELBOW - 1] = so3_exp(np.array([0, np.deg2rad(-90.0), 0]))  # left elbow flexion
    c = np.rad2deg(limit_components(R))
    np.testing.assert_allclose(c[0, LEFT_KNEE - 1], [40.0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(c[2, LEFT_ELBOW - 1], [0, -90.0, 0], atol=1e-9)
    v = np.rad2deg(limit_violation_rad(R))
    assert v[0].max() == 0 and v[2].max() == 0
    np.testing.assert_allclose(v[1, LEFT_KNEE - 1, 0], 10.0, atol=1e-9)


# --------------------------------------------------------------------------------------------
# contacts


def test_foot_contacts_still_on_floor_versus_lifted_or_moving() -> None:
    sk = default_skeleton(1.75)
    rest = foot_rest_heights_m(sk)
    T = 60
    J = np.zeros((T, NUM_JOINTS, 3))
    J[:, list(FOOT_JOINTS), 2] = 0.2 + rest               # standing on a floor at z = 0.2
    J[30:, 7, 2] += 0.25                                   # left ankle lifted
    J[:, 8, 0] = np.arange(T) * 0.05                       # right ankle sliding at 1.5 m/s
    c = estimate_foot_contacts(J, 0.2, 30.0, rest)
    assert c.shape == (T, 21) and c.dtype == np.float32
    assert np.all(c[:, [j - 1 for j in range(1, 22) if j not in FOOT_JOINTS]] == 0)
    assert c[5:25, 6].min() > 0.9 and c[35:, 6].max() < 0.05      # joint 7 -> column 6
    assert c[:, 7].max() < 0.05                                     # the sliding one
    assert c[:, 9].min() > 0.9                                      # left foot, still


# --------------------------------------------------------------------------------------------
# pieces of the solver


def test_active_fk_matches_body_fk() -> None:
    rng = np.random.default_rng(1)
    sk = default_skeleton(1.62)
    R_root = quat_to_matrix(random_quat(rng, (2, 5)))
    R_local = so3_exp(rng.normal(0, 0.5, (2, 5, 21, 3)))
    J, G = fk.fk_numpy(R_root, np.zeros((2, 5, 3)), R_local, sk.offsets_m)
    off = opt._offset_tensors(sk.offsets_m, dtype=torch.float64)
    L = torch.as_tensor(R_local[..., [j - 1 for j in opt.ACTIVE_JOINTS], :, :])
    G_trk, G_head, p_head, p_feet = opt.active_fk(torch.as_tensor(R_root), L, off)
    np.testing.assert_allclose(G_trk.numpy(), G[..., [0, 1, 2, 4, 5, 16, 17, 18, 19], :, :],
                               atol=1e-12)
    np.testing.assert_allclose(G_head.numpy(), G[..., 15, :, :], atol=1e-12)
    np.testing.assert_allclose(p_head.numpy(), J[..., 15, :], atol=1e-12)
    np.testing.assert_allclose(p_feet.numpy(), J[..., [7, 8, 10, 11], :], atol=1e-12)


def test_exp_map_matches_numpy_and_has_finite_gradient_at_zero() -> None:
    rv = np.concatenate([np.zeros((1, 3)), np.random.default_rng(2).normal(0, 1.0, (20, 3))])
    v = torch.tensor(rv, dtype=torch.float32, requires_grad=True)
    R, qw, qv = opt._exp_quat(v)
    np.testing.assert_allclose(R.detach().numpy(), so3_exp(rv), atol=2e-6)
    q = np.concatenate([qw.detach().numpy(), qv.detach().numpy()], axis=-1)
    np.testing.assert_allclose(q, rotvec_to_quat(rv), atol=2e-6)
    (R.sum() + qv.sum()).backward()
    assert torch.isfinite(v.grad).all()


def test_smooth_channels_solves_the_quadratic_problem() -> None:
    rng = np.random.default_rng(4)
    T, mu = 40, 3.0
    y = rng.normal(size=(T, 2))
    lam = rng.uniform(0.0, 2.0, (T, 2))
    lam[10:15, 0] = 0.0
    x = opt.smooth_channels(y, lam, mu)
    D = np.diff(np.eye(T), n=2, axis=0)
    for c in range(2):
        A = np.diag(lam[:, c]) + mu * D.T @ D
        np.testing.assert_allclose(x[:, c], np.linalg.solve(A + 1e-9 * mu * np.eye(T),
                                                            lam[:, c] * y[:, c]), atol=1e-8)


@pytest.mark.parametrize("spacing", [4, 16, 64])
def test_coarse_basis_is_a_partition_of_unity(spacing: int) -> None:
    M = opt._hat_basis(96, spacing)
    np.testing.assert_allclose(M.sum(axis=1), 1.0)
    assert M.min() >= 0 and M.shape[1] == len(range(0, 96, spacing)) + 1
    ramp = np.arange(96.0)  # linear functions are reproduced exactly
    knots = np.append(np.arange(0, 96, spacing), 95)
    np.testing.assert_allclose(M @ knots, ramp, atol=1e-12)


@pytest.mark.parametrize("T", [1, 50, 96, 97, 300, 1000])
def test_window_spans_cover_the_take(T: int) -> None:
    spans = opt.window_spans(T, 96, 16)
    assert spans[0][0] == 0 and spans[-1][1] == T
    assert all(b - a == min(T, 96) for a, b in spans)
    covered = np.zeros(T, bool)
    for (a, b), (c, _) in zip(spans, spans[1:]):
        assert c <= b - 16 or c == T - 96  # consecutive windows overlap by >= 16 frames
        assert c < b
    for a, b in spans:
        covered[a:b] = True
    assert covered.all()


def test_params_overrides_and_errors() -> None:
    p = opt.RoshiOptParams.from_params({"w_imu": 10, "iterations": 3, "warm_start": False})
    assert p.w_imu == 10.0 and p.iterations == 3 and p.warm_start is False
    for bad in ({"w_bogus": 1}, {"iterations": 2.5}, {"w_imu": -1.0}, {"w_imu": "x"},
                {"overlap_frames": 200}, {"dtype": "float16"}, {"warm_start": 1}):
        with pytest.raises(RoshiError):
            opt.RoshiOptParams.from_params(bad)


# --------------------------------------------------------------------------------------------
# the method on a synthetic take


def test_result_layout_and_provenance(take, result) -> None:
    res, events = result
    T = len(take.inputs)
    assert res.method == "roshi-opt" and len(res) == T
    assert res.skeleton is take.inputs.skeleton
    np.testing.assert_array_equal(res.valid, take.inputs.head_valid)
    assert np.all(np.isfinite(res.joints_world)) and np.all(np.isfinite(res.body_quats))
    assert res.contacts.min() >= 0 and res.contacts.max() <= 1
    feet_cols = [j - 1 for j in FOOT_JOINTS]
    others = [k for k in range(21) if k not in feet_cols]
    assert np.all(res.contacts[:, others] == 0) and res.contacts[:, feet_cols].max() > 0.9
    # joints are the FK of the pose
    J, _ = fk.fk_numpy(quat_to_matrix(res.T_world_root[:, :4]), res.T_world_root[:, 4:],
                       quat_to_matrix(res.body_quats), res.skeleton.offsets_m)
    np.testing.assert_allclose(res.joints_world, J, atol=1e-5)
    prov = res.provenance
    assert prov["method"] == "roshi-opt" and prov["params"]["window_frames"] == 96
    assert prov["iterations"] > 0 and prov["windows"] >= 4
    assert set(prov["residuals"]["final"]) == set(opt.TERMS)
    fr = [f for f, _ in events]
    assert fr == sorted(fr) and fr[-1] == 1.0


def test_optimisation_reduces_the_objective_and_every_prior_term(take, result) -> None:
    res, _ = result
    r = res.provenance["residuals"]
    r0, r1 = r["initial"], r["final"]
    assert r["final_weighted_total"] < 0.05 * r["initial_weighted_total"]
    # terms the IMU baseline violates all go down
    for k in ("limits", "smooth_rot", "smooth_root", "skate", "floor"):
        assert r1[k] < r0[k], k
    # the baseline copies the measurements (zero data residual); the fit stays at noise level,
    # below what the true motion scores against the noisy measurements
    truth = opt.OptState(take.R_world_root, take.R_local, take.t_world_root)
    rt = opt.evaluate_terms(take.inputs, truth, res.contacts,
                            opt.RoshiOptParams.from_params(_PARAMS))
    for k in ("head_pos", "head_rot", "imu"):
        assert r1[k] < 1.2 * rt[k], (k, r1[k], rt[k])


def test_recovers_the_true_motion_better_than_the_imu_baseline(take, result) -> None:
    res, _ = result
    init = opt.initial_state(take.inputs)
    e_init = _mpjpe_cm(init.joints(take.inputs.skeleton.offsets_m), take.joints_world)
    e_opt = _mpjpe_cm(res.joints_world.astype(np.float64), take.joints_world)
    assert e_opt < 0.85 * e_init, (e_init, e_opt)
    # the tracked bones' orientations are denoised
    G = res.R_world_B()
    G0 = fk.local_to_global(init.R_world_root, init.R_local)
    seg = [0, 1, 2, 4, 5, 16, 17, 18, 19]
    def err(A: np.ndarray) -> float:
        return float(np.rad2deg(geodesic_distance_matrix(A[:, seg], take.R_world_B[:, seg])).mean())
    assert err(G) < 0.75 * err(G0)


def test_beats_the_imu_baselines_of_the_registry(take, result) -> None:
    res, _ = result
    e_opt = _mpjpe_cm(res.joints_world[res.valid], take.joints_world[res.valid])
    for name, params in (("imu-naive", {}), ("imu-root", {"root_source": "chain"})):
        base = run_method(name, take.inputs, MethodConfig(params=params))
        v = base.valid
        assert e_opt < 0.85 * _mpjpe_cm(base.joints_world[v], take.joints_world[v]), name


def test_joint_limits_and_floor_are_respected(take, result) -> None:
    res, _ = result
    inputs = take.inputs
    init = opt.initial_state(inputs)
    knees = [LEFT_KNEE - 1, RIGHT_KNEE - 1]
    flex0 = np.rad2deg(limit_components(init.R_local)[:, knees, 0])
    flex = np.rad2deg(limit_components(quat_to_matrix(res.body_quats))[:, knees, 0])
    assert flex0.min() < -5.0          # the noisy baseline hyperextends the knees ...
    assert flex.min() > -1.5           # ... the optimised motion does not
    v = np.rad2deg(limit_violation_rad(quat_to_matrix(res.body_quats)))
    assert v.max() < 2.0, JOINT_NAMES[1 + int(np.argmax(v.max(axis=(0, 2))))]
    feet = list(FOOT_JOINTS)
    J0 = init.joints(inputs.skeleton.offsets_m)
    assert (J0[:, feet, 2] - inputs.floor_z).min() < 0.0     # the baseline goes through the floor
    assert (res.joints_world[:, feet, 2] - inputs.floor_z).min() > 0.0


def test_short_takes_and_gaps_are_handled() -> None:
    tk = synthetic_pose_take(2.0, seed=5, gaps=False)
    inp = tk.inputs
    bv = inp.bone_valid.copy()
    bv[:, 4] = False                        # right forearm never valid
    hv = inp.head_valid.copy()
    hv[:10] = False                         # head missing at the start
    R = inp.R_world_B.copy()
    R[~bv] = np.nan
    Tc = inp.T_world_cpf.copy()
    Tc[~hv] = np.nan
    inp = replace(inp, bone_valid=bv, head_valid=hv, R_world_B=R, T_world_cpf=Tc)
    res = opt.run_roshi_opt(inp, MethodConfig(params={"iterations": 3}))
    assert np.all(np.isfinite(res.joints_world))
    np.testing.assert_array_equal(res.valid, hv)
    for n in (1, 2):
        one = replace(inp, t_ns=inp.t_ns[:n], R_world_B=inp.R_world_B[:n], bone_valid=bv[:n],
                      T_world_cpf=tk.inputs.T_world_cpf[:n], head_valid=np.ones(n, bool),
                      calibration_versions=inp.calibration_versions[:n])
        r1 = opt.run_roshi_opt(one, MethodConfig(params={"iterations": 2}))
        assert len(r1) == n and np.all(np.isfinite(r1.joints_world))


def test_bad_inputs_and_cancel() -> None:
    tk = synthetic_pose_take(1.0, seed=6, gaps=False)
    inp = tk.inputs
    no_head = replace(inp, head_valid=np.zeros(len(inp), bool),
                      T_world_cpf=np.full_like(inp.T_world_cpf, np.nan))
    with pytest.raises(RoshiError, match="head"):
        opt.run_roshi_opt(no_head)
    with pytest.raises(RoshiError):
        opt.run_roshi_opt(inp, MethodConfig(params={"bogus": 1}))
    with pytest.raises(MethodCancelled):
        opt.run_roshi_opt(inp, MethodConfig(cancel=lambda: True))
    if not torch.cuda.is_available():
        with pytest.raises(RoshiError, match="CUDA"):
            opt.run_roshi_opt(inp, MethodConfig(device="cuda"))


def test_solver_threads_are_scoped() -> None:
    tk = synthetic_pose_take(1.0, seed=8, gaps=False)
    seen: list[int] = []
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        opt.run_roshi_opt(tk.inputs, MethodConfig(params={"iterations": 1},
                                                  progress=lambda f, m: seen.append(
                                                      torch.get_num_threads())))
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    assert 1 in seen  # the solver ran on its own setting (cpu_threads = 1)


def test_float64_and_float32_agree() -> None:
    tk = synthetic_pose_take(3.0, seed=7)
    p = {"iterations": 10}
    r32 = opt.run_roshi_opt(tk.inputs, MethodConfig(params=p))
    r64 = opt.run_roshi_opt(tk.inputs, MethodConfig(params={**p, "dtype": "float64"}))
    assert np.abs(r32.joints_world - r64.joints_world).max() < 0.01
