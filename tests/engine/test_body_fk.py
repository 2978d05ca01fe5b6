"""Forward kinematics, the default skeleton and torch SO(3) helpers against hand-computed poses."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roshi_engine.body import fk
from roshi_engine.body.skeleton import (Skeleton, default_skeleton, pelvis_height_m, rest_joints,
                                        skeleton_from_joints)
from roshi_engine.body.topology import HEAD, LEFT_ELBOW, LEFT_SHOULDER, LEFT_WRIST, NUM_JOINTS, PARENTS
from roshi_engine.geometry import torch_so3
from roshi_engine.geometry.so3 import matrix_to_quat, quat_to_matrix, random_quat, so3_exp


def _rz(a: float) -> np.ndarray:
    return so3_exp(np.array([0.0, 0.0, a]))


def test_rest_pose_fk_is_the_template_offsets() -> None:
    sk = default_skeleton(1.70)
    I = np.broadcast_to(np.eye(3), (21, 3, 3))
    J, R = fk.fk_numpy(np.eye(3), np.zeros(3), I, sk.offsets_m)
    np.testing.assert_allclose(J, rest_joints(sk), atol=1e-12)
    np.testing.assert_allclose(R, np.broadcast_to(np.eye(3), (22, 3, 3)), atol=1e-12)


def test_elbow_bend_hand_computed() -> None:
    # Bend the left elbow 90 deg about the bone's y axis: forearm (along +x) turns to -z ... Ry(+90) x = -z.
    sk = default_skeleton(1.70)
    R_local = np.broadcast_to(np.eye(3), (21, 3, 3)).copy()
    R_local[LEFT_ELBOW - 1] = so3_exp(np.array([0.0, np.pi / 2, 0.0]))
    J, _ = fk.fk_numpy(np.eye(3), np.array([1.0, 2.0, 3.0]), R_local, sk.offsets_m)
    P = rest_joints(sk) + np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(J[LEFT_ELBOW], P[LEFT_ELBOW], atol=1e-12)
    off = sk.offsets_m[LEFT_WRIST]
    expected = P[LEFT_ELBOW] + np.array([off[2], off[1], -off[0]])  # Ry(90): (x,y,z)->(z,y,-x)
    np.testing.assert_allclose(J[LEFT_WRIST], expected, atol=1e-12)


def test_root_rotation_rotates_everything() -> None:
    sk = default_skeleton(1.8)
    I = np.broadcast_to(np.eye(3), (21, 3, 3))
    J, R = fk.fk_numpy(_rz(0.7), np.zeros(3), I, sk.offsets_m)
    np.testing.assert_allclose(J, rest_joints(sk) @ _rz(0.7).T, atol=1e-12)
    np.testing.assert_allclose(R[LEFT_SHOULDER], _rz(0.7), atol=1e-12)


def test_torch_matches_numpy_and_is_batched() -> None:
    rng = np.random.default_rng(0)
    sk = default_skeleton(1.6)
    Rl = quat_to_matrix(random_quat(rng, (4, 5, 21)))
    Rr = quat_to_matrix(random_quat(rng, (4, 5)))
    t = rng.normal(size=(4, 5, 3))
    Jn, Rn = fk.fk_numpy(Rr, t, Rl, sk.offsets_m)
    Jt, Rt = fk.forward_kinematics(torch.tensor(Rr), torch.tensor(t), torch.tensor(Rl), sk.offsets_m)
    np.testing.assert_allclose(Jt.numpy(), Jn, atol=1e-10)
    np.testing.assert_allclose(Rt.numpy(), Rn, atol=1e-10)
    # local <-> global round trip, numpy and torch
    root, loc = fk.global_to_local(Rn)
    np.testing.assert_allclose(fk.local_to_global(root, loc), Rn, atol=1e-10)
    root_t, loc_t = fk.global_to_local(torch.tensor(Rn))
    np.testing.assert_allclose(loc_t.numpy(), Rl, atol=1e-10)


def test_fk_is_differentiable() -> None:
    sk = default_skeleton()
    rv = torch.zeros(21, 3, dtype=torch.float64, requires_grad=True)
    J, _ = fk.forward_kinematics(torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64),
                                 torch_so3.so3_exp(rv), sk.offsets_m)
    J[LEFT_WRIST, 2].backward()
    assert rv.grad is not None and torch.isfinite(rv.grad).all() and rv.grad.abs().sum() > 0


def test_cpf_and_root_from_cpf_are_inverse() -> None:
    rng = np.random.default_rng(1)
    sk = default_skeleton(1.75)
    Rl = quat_to_matrix(random_quat(rng, (6, 21)))
    Rr = quat_to_matrix(random_quat(rng, 6))
    t = rng.normal(size=(6, 3))
    J, R = fk.fk_numpy(Rr, t, Rl, sk.offsets_m)
    T_cpf = fk.cpf_pose(R, J, sk.T_head_cpf)
    # hand-computed: head position + R_head @ (0, 0.025 s, 0.08 s)
    s = 1.75 / 1.70
    np.testing.assert_allclose(T_cpf[:, 4:], J[:, HEAD] + np.einsum("nij,j->ni", R[:, HEAD],
                                                                    [0, 0.025 * s, 0.08 * s]), atol=1e-12)
    T_root = fk.root_from_cpf(T_cpf, Rl, sk)
    np.testing.assert_allclose(T_root[:, 4:], t, atol=1e-9)
    np.testing.assert_allclose(quat_to_matrix(T_root[:, :4]), Rr, atol=1e-9)


def test_default_skeleton_proportions() -> None:
    sk = default_skeleton(1.70)
    P = rest_joints(sk)
    eye = pelvis_height_m(sk) + P[HEAD, 1] + sk.T_head_cpf[5]
    assert 0.92 < eye / 1.70 < 0.95  # eye height ~ 0.936 H
    assert 0.55 < pelvis_height_m(sk) / 1.70 < 0.59
    np.testing.assert_allclose(default_skeleton(1.87).bone_lengths, sk.bone_lengths * 1.1, rtol=1e-12)
    with pytest.raises(ValueError):
        default_skeleton(3.0)


def test_skeleton_from_joints_recovers_lengths() -> None:
    rng = np.random.default_rng(2)
    truth = default_skeleton(1.9)
    Rl = quat_to_matrix(random_quat(rng, (10, 21)))
    J, _ = fk.fk_numpy(np.broadcast_to(np.eye(3), (10, 3, 3)), np.zeros((10, 3)), Rl, truth.offsets_m)
    J[3, 5] = np.nan
    est = skeleton_from_joints(J)
    np.testing.assert_allclose(est.bone_lengths, truth.bone_lengths, rtol=1e-9)
    assert abs(est.height_m - 1.9) < 1e-6
    back = Skeleton.from_dict(est.to_dict())
    np.testing.assert_array_equal(back.offsets_m, est.offsets_m)


def test_torch_so3_helpers() -> None:
    rng = np.random.default_rng(3)
    q = random_quat(rng, 50)
    R = torch.tensor(quat_to_matrix(q))
    np.testing.assert_allclose(torch_so3.quat_to_matrix(torch.tensor(q)).numpy(), R.numpy(), atol=1e-12)
    qb = torch_so3.matrix_to_quat(R).numpy()
    np.testing.assert_allclose(np.abs((qb * q).sum(-1)), 1.0, atol=1e-10)
    rv = torch_so3.so3_log(R)
    np.testing.assert_allclose(torch_so3.so3_exp(rv).numpy(), R.numpy(), atol=1e-9)
    np.testing.assert_allclose(torch_so3.rot6d_to_matrix(torch_so3.matrix_to_rot6d(R)).numpy(), R.numpy(),
                               atol=1e-12)
    noisy = R + 0.01 * torch.tensor(rng.normal(size=(50, 3, 3)))
    P = torch_so3.project_to_so3(noisy)
    np.testing.assert_allclose(torch.linalg.det(P).numpy(), 1.0, atol=1e-9)
    ang = torch_so3.geodesic_angle(R, R @ torch_so3.so3_exp(torch.tensor([[0.0, 0.0, 0.3]], dtype=R.dtype)))
    np.testing.assert_allclose(ang.numpy(), 0.3, atol=1e-9)
    assert matrix_to_quat(np.eye(3))[0] == 1.0
    assert PARENTS[0] == -1 and NUM_JOINTS == 22


def test_skeleton_from_posed_joints_reproduces_the_joints() -> None:
    from roshi_engine.body.skeleton import skeleton_from_posed_joints
    rng = np.random.default_rng(4)
    off = default_skeleton(1.8).offsets_m + rng.normal(scale=0.02, size=(22, 3))  # a non-template body
    off[0] = 0
    truth = Skeleton(offsets_m=off, height_m=1.8)
    Rl = quat_to_matrix(random_quat(rng, (20, 21)))
    Rr = quat_to_matrix(random_quat(rng, 20))
    J, R = fk.fk_numpy(Rr, rng.normal(size=(20, 3)), Rl, truth.offsets_m)
    est = skeleton_from_posed_joints(J, R, symmetric=False)
    np.testing.assert_allclose(est.offsets_m, truth.offsets_m, atol=1e-9)
    J2, _ = fk.fk_numpy(Rr, J[:, 0], Rl, est.offsets_m)
    np.testing.assert_allclose(J2, J, atol=1e-9)
    # template directions with measured lengths cannot do that on this body
    J3, _ = fk.fk_numpy(Rr, J[:, 0], Rl, skeleton_from_joints(J).offsets_m)
    assert np.abs(J3 - J).max() > 0.01
