"""Fitting the body model to mocap joints: exact start, recovery of a known skeleton and pose."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roshi_engine.body import topology as smpl
from roshi_engine.body.fk import fk_numpy, global_to_local
from roshi_engine.body.skeleton import Skeleton, default_skeleton
from roshi_engine.evaluation.body_fit import BodyFitConfig, fit_body, initial_rotations
from roshi_engine.geometry.so3 import so3_exp

torch.set_num_threads(1)
LEAVES = (10, 11, 15, 20, 21)


def _take(T: int, seed: int = 0, direction_noise_m: float = 0.0):
    """FK joints of a known skeleton (template directions, other bone lengths, optional
    symmetric offset changes) in a moving, turning pose. Returns (joints, skeleton)."""
    rng = np.random.default_rng(seed)
    base = default_skeleton(1.65)
    scale = np.exp(rng.normal(0.0, 0.05, 22))
    scale = 0.5 * (scale + scale[list(smpl.MIRROR)])
    off = base.offsets_m * scale[:, None] * 1.06
    d = rng.normal(0.0, direction_noise_m, (22, 3))
    off = off + 0.5 * (d + d[list(smpl.MIRROR)] * np.array([-1.0, 1.0, 1.0]))
    off[0] = 0.0
    sk = Skeleton(offsets_m=off, height_m=1.75)
    t = np.arange(T) / 30.0
    rv = (0.6 * np.sin(2 * np.pi * 0.5 * t[:, None, None] + rng.uniform(0, 6, (1, 21, 3)))
          * rng.uniform(0.3, 1.0, (1, 21, 3)))
    R_loc = so3_exp(rv)
    R_loc[:, [j - 1 for j in LEAVES]] = np.eye(3)
    R_root = so3_exp(np.stack([0.1 * np.sin(t), 0.1 * np.cos(t), 1.0 * t], 1)
                     + np.array([np.pi / 2, 0.0, 0.0]))
    t_root = np.stack([0.5 * t, 0.1 * t, 0.95 + 0.02 * np.sin(3 * t)], 1)
    J, _ = fk_numpy(R_root, t_root, R_loc, sk.offsets_m)
    return J, sk


def test_initial_rotations_exact_for_the_true_skeleton():
    J, sk = _take(20, seed=3, direction_noise_m=0.02)
    R = initial_rotations(J, sk.offsets_m)
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
    R_root, R_loc = global_to_local(R)
    J2, _ = fk_numpy(R_root, J[:, 0], R_loc, sk.offsets_m)
    np.testing.assert_allclose(J2, J, atol=1e-9)


def test_fit_recovers_skeleton_and_pose_within_mm():
    J, sk = _take(40, seed=1, direction_noise_m=0.02)
    fit = fit_body(J, BodyFitConfig(iterations=(50, 0, 0), polish_iterations=(80, 40, 10)))
    assert fit.joints_world.shape == (40, 22, 3) and fit.R_local.shape == (40, 21, 3, 3)
    assert fit.body_quats.shape == (40, 21, 4) and fit.T_world_root.shape == (40, 7)
    assert fit.skeleton.source == "fitted"
    err_mm = 1000.0 * np.linalg.norm(fit.joints_world - J, axis=-1)
    assert err_mm.mean() < 0.3 and err_mm.max() < 1.0, (err_mm.mean(), err_mm.max())
    np.testing.assert_allclose(fit.residual_cm, err_mm / 10.0, atol=1e-9)
    assert np.abs(fit.skeleton.bone_lengths - sk.bone_lengths).max() < 2e-3
    # FK of the returned rotations/root with the returned skeleton reproduces the joints
    from roshi_engine.geometry.so3 import quat_to_matrix
    J2, _ = fk_numpy(quat_to_matrix(fit.T_world_root[:, :4]), fit.T_world_root[:, 4:],
                     fit.R_local, fit.skeleton.offsets_m)
    np.testing.assert_allclose(J2, fit.joints_world, atol=1e-6)
    assert fit.joint_residual_cm.shape == (22,) and fit.mean_residual_cm < 0.05


def test_fit_with_missing_joints_and_deterministic():
    J, _ = _take(24, seed=2)
    J_obs = J.copy()
    J_obs[5:8, smpl.LEFT_WRIST] = np.nan
    J_obs[10, smpl.HEAD] = np.nan
    cfg = BodyFitConfig(iterations=(30, 0, 0), polish_iterations=(40, 20, 10), chunk_frames=12)
    a = fit_body(J_obs, cfg)
    assert np.isfinite(a.joints_world).all()
    assert np.isnan(a.residual_cm[5:8, smpl.LEFT_WRIST]).all()
    assert np.isfinite(a.residual_cm[:5]).all()
    gap_err = np.linalg.norm(a.joints_world[5:8, smpl.LEFT_WRIST] - J[5:8, smpl.LEFT_WRIST],
                             axis=-1)
    assert gap_err.max() < 0.05          # bridged from the neighbours (the elbow still observed)
    b = fit_body(J_obs, cfg)
    np.testing.assert_array_equal(a.joints_world, b.joints_world)


class _LinearShapeModel:
    """A stand-in for SmplhModel: rest joints linear in the betas."""

    def __init__(self, rng):
        from roshi_engine.body.skeleton import rest_joints
        self.J0 = rest_joints(default_skeleton(1.70))
        self.B = rng.normal(0.0, 0.01, (22, 3, 16))

    def joints_rest(self, betas):
        return self.J0 + self.B @ np.asarray(betas, dtype=np.float64)

    def skeleton(self, betas):
        J = self.joints_rest(betas)
        off = np.zeros((22, 3))
        for j in range(1, 22):
            off[j] = J[j] - J[smpl.PARENTS[j]]
        return Skeleton(offsets_m=off, betas=np.asarray(betas, dtype=np.float64), source="smplh")


def test_fit_smplh_betas():
    model = _LinearShapeModel(np.random.default_rng(5))
    true_betas = np.linspace(-1.0, 1.0, 16)
    sk = model.skeleton(true_betas)
    J, _ = _take(12, seed=4)
    # re-pose the take on the SMPL-H-shaped skeleton
    R = initial_rotations(J, default_skeleton(1.65).offsets_m)
    R_root, R_loc = global_to_local(R)
    J, _ = fk_numpy(R_root, J[:, 0], R_loc, sk.offsets_m)
    fit = fit_body(J, BodyFitConfig(iterations=(30, 0, 0), polish_iterations=(60, 20, 0),
                                    skeleton_weight=1e-6),
                   smplh=model)
    assert fit.mean_residual_cm < 0.2
    assert np.abs(fit.skeleton.bone_lengths - sk.bone_lengths).max() < 3e-3


def test_bad_input():
    with pytest.raises(ValueError):
        fit_body(np.zeros((5, 21, 3)))
    with pytest.raises(ValueError):
        fit_body(np.full((5, 22, 3), np.nan))
