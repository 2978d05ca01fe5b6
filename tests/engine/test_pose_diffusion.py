"""The diffusion pose methods end to end with a tiny randomly initialised prior."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from roshi_engine.body.fk import cpf_pose
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.geometry.so3 import quat_to_matrix
from roshi_engine.pose.methods import MethodCancelled, MethodConfig, run_method
from roshi_engine.pose.methods.diffusion import (egoallo_root, fill_head, resolve_params,
                                                 run_egoallo, run_roshi)
from roshi_engine.pose.prior.checkpoint import save_prior
from roshi_engine.pose.prior.config import small_config
from roshi_engine.pose.prior.denoiser import Denoiser
from roshi_engine.pose.synthetic import synthetic_pose_take

torch.set_num_threads(1)
FAST = {"steps": 2, "inner_iters": 1, "inner_from_step": 0, "post_iters": 2}


@pytest.fixture(scope="module")
def prior_dir(tmp_path_factory):
    cfg = small_config().with_(d_latent=32, d_feedforward=64, num_heads=2, encoder_layers=1,
                               decoder_layers=1, d_noise_emb=16, name="tiny-test")
    torch.manual_seed(0)
    out = tmp_path_factory.mktemp("prior")
    save_prior(Denoiser(cfg), cfg, out, {"name": "tiny test prior"})
    return str(out)


@pytest.fixture(scope="module")
def take():
    return synthetic_pose_take(seconds=5.0, seed=0)   # 150 frames: two windows, gaps


def _config(prior_dir, **kw):
    params = {**FAST, **kw.pop("params", {})}
    return MethodConfig(prior_path=prior_dir, params=params, **kw)


def _check_result(res, inputs, method):
    T = len(inputs)
    assert res.method == method
    assert res.body_quats.shape == (T, 21, 4) and res.T_world_root.shape == (T, 7)
    assert res.joints_world.shape == (T, 22, 3) and res.contacts.shape == (T, 21)
    for a in (res.body_quats, res.T_world_root, res.joints_world, res.contacts):
        assert np.all(np.isfinite(a))
    assert np.allclose(np.linalg.norm(res.body_quats, axis=-1), 1.0, atol=1e-6)
    assert np.all((res.contacts >= 0) & (res.contacts <= 1))
    assert np.array_equal(res.valid, inputs.head_valid)
    assert res.skeleton == inputs.skeleton or res.skeleton.to_dict() == inputs.skeleton.to_dict()
    # the root follows the head: FK of the result puts the CPF on the head trajectory
    G = res.R_world_B()
    T_cpf = cpf_pose(G, res.joints_world.astype(np.float64), res.skeleton.T_head_cpf)
    v = res.valid
    assert np.allclose(T_cpf[v, 4:], inputs.T_world_cpf[v, 4:], atol=1e-4)
    R_err = (np.swapaxes(quat_to_matrix(T_cpf[v, :4]), -1, -2)
             @ quat_to_matrix(inputs.T_world_cpf[v, :4]))
    assert np.allclose(R_err, np.eye(3), atol=1e-4)
    prov = res.provenance
    assert prov["method"] == method
    assert prov["prior"]["sha256"] and len(prov["prior"]["sha256"]) == 64
    assert prov["prior"]["path"]
    assert prov["steps"] == FAST["steps"] and prov["seed"] == 0
    assert prov["guidance_iterations"] == {"inner": 1, "post": 2}
    assert prov["guidance"]["imu"] is (method == "roshi")


def test_roshi_end_to_end(prior_dir, take) -> None:
    inputs = take.inputs
    assert not inputs.head_valid.all() and not inputs.bone_valid.all()   # gaps in the take
    steps = []
    res = run_method("roshi", inputs, _config(prior_dir, progress=lambda f, m: steps.append(f)))
    _check_result(res, inputs, "roshi")
    assert steps[-1] == 1.0 and steps == sorted(steps)


def test_egoallo_end_to_end_and_root(prior_dir) -> None:
    inputs = synthetic_pose_take(seconds=2.0, seed=4).inputs
    res = run_egoallo(inputs, _config(prior_dir))
    _check_result(res, inputs, "egoallo")
    root = egoallo_root(inputs, _config(prior_dir))
    assert root.shape == (len(inputs), 7)
    assert np.allclose(root, res.T_world_root)


def test_imu_guidance_pulls_the_tracked_bones_to_the_imus(prior_dir) -> None:
    """With a random prior, the guided method must still land the tracked bones near the IMUs."""
    inputs = synthetic_pose_take(seconds=2.0, seed=5).inputs
    params = {"post_iters": 8, "weights": {"prior_rot": 0.1, "delta_smooth": 1.0}}
    ego = run_egoallo(inputs, _config(prior_dir, params=params))
    ros = run_roshi(inputs, _config(prior_dir, params=params))

    def err(res):
        G = res.R_world_B()
        ok = inputs.bone_valid[:, [5, 6, 7, 8]] & res.valid[:, None]
        M = np.swapaxes(G[:, [1, 2, 4, 5]], -1, -2) @ inputs.R_world_B[:, [5, 6, 7, 8]]
        ang = np.degrees(np.arccos(np.clip((np.trace(M, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))
        return float(ang[ok].mean())
    assert err(ros) < 0.5 * err(ego), (err(ros), err(ego))


def test_seeded(prior_dir) -> None:
    inputs = synthetic_pose_take(seconds=1.0, seed=1).inputs
    a = run_roshi(inputs, _config(prior_dir, seed=5))
    b = run_roshi(inputs, _config(prior_dir, seed=5))
    c = run_roshi(inputs, _config(prior_dir, seed=6))
    assert np.array_equal(a.body_quats, b.body_quats)
    assert not np.allclose(a.body_quats, c.body_quats)


def test_threads_param_is_restored(prior_dir) -> None:
    inputs = synthetic_pose_take(seconds=0.5, seed=3, gaps=False).inputs
    before = torch.get_num_threads()
    res = run_roshi(inputs, _config(prior_dir, params={"threads": 2}))
    assert torch.get_num_threads() == before
    assert res.provenance["params"]["threads"] == 2


def test_short_take_ddim(prior_dir) -> None:
    inputs = synthetic_pose_take(seconds=0.1, seed=2, gaps=False).inputs   # 3 frames
    res = run_roshi(inputs, _config(prior_dir, params={"scheme": "ddim", "window": 16,
                                                       "overlap": 4}))
    assert len(res) == 3 and np.all(np.isfinite(res.joints_world))


def test_params_checked(prior_dir, take) -> None:
    with pytest.raises(RoshiError, match="unknown parameter"):
        run_roshi(take.inputs, _config(prior_dir, params={"stepz": 3}))
    with pytest.raises(RoshiError, match="weight"):
        resolve_params("roshi", {"weights": {"imu_elbow": 1.0}})
    with pytest.raises(RoshiError):
        resolve_params("roshi", {"scheme": "ddpm"})
    with pytest.raises(RoshiError):
        resolve_params("roshi", {"window": 32, "overlap": 40})
    p = resolve_params("roshi", {"steps": "5"})
    assert p["steps"] == 5 and p["window"] == 128 and p["overlap"] == 32


def test_cancel(prior_dir, take) -> None:
    calls = []

    def cancel():
        calls.append(1)
        return len(calls) >= 2

    with pytest.raises(MethodCancelled):
        run_roshi(take.inputs, _config(prior_dir, cancel=cancel))


def test_no_head_and_cuda(prior_dir, take) -> None:
    from dataclasses import replace
    inputs = take.inputs
    bad = replace(inputs, head_valid=np.zeros(len(inputs), bool),
                  T_world_cpf=np.full_like(inputs.T_world_cpf, np.nan))
    with pytest.raises(InputFileError, match="head"):
        run_roshi(bad, _config(prior_dir))
    if not torch.cuda.is_available():
        with pytest.raises(RoshiError, match="cuda"):
            run_roshi(inputs, _config(prior_dir, device="cuda"))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA GPU")
def test_cuda_matches_shapes(prior_dir) -> None:
    inputs = synthetic_pose_take(seconds=2.0, seed=1).inputs
    res = run_roshi(inputs, _config(prior_dir, device="cuda"))
    assert np.all(np.isfinite(res.joints_world)) and len(res) == len(inputs)


def test_fill_head() -> None:
    from roshi_engine.geometry.so3 import quat_slerp, yaw_quat
    T = 6
    q = yaw_quat(np.linspace(0, 1.0, T))
    p = np.stack([np.arange(T, dtype=float), np.zeros(T), np.ones(T)], -1)
    Tc = np.concatenate([q, p], -1)
    valid = np.array([False, True, False, False, True, False])
    filled = fill_head(np.where(valid[:, None], Tc, np.nan), valid)
    assert np.all(np.isfinite(filled))
    assert np.allclose(filled[valid], Tc[valid])
    assert np.allclose(filled[0], Tc[1]) and np.allclose(filled[5], Tc[4])
    assert np.allclose(filled[2, 4:], [2.0, 0, 1]) and np.allclose(filled[3, 4:], [3.0, 0, 1])
    mid = quat_slerp(Tc[1, :4], Tc[4, :4], 1 / 3)
    assert np.allclose(np.abs(np.sum(filled[2, :4] * mid)), 1.0, atol=1e-9)
    with pytest.raises(ValueError):
        fill_head(Tc, np.zeros(T, bool))
