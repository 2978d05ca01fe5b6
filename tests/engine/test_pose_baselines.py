"""The IMU baselines (`pose.methods.imu_baselines`) and the method registry (`pose.methods`)."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from _pose_synth import replace_head_valid, write_synth_session
from roshi_engine.body.fk import cpf_pose, fk_numpy
from roshi_engine.body.skeleton import default_skeleton, pelvis_height_m, rest_joints
from roshi_engine.errors import RoshiError
from roshi_engine.geometry.so3 import quat_to_matrix
from roshi_engine.pose import methods as registry
from roshi_engine.pose.inputs import load_pose_inputs
from roshi_engine.pose.methods import (METHOD_NAMES, MethodCancelled, MethodConfig,
                                       MethodUnavailable, resolve_method, run_method)
from roshi_engine.pose.methods.imu_baselines import (SPINE_CHAIN, foot_contacts,
                                                     naive_root_offset_m)
from roshi_engine.pose.result import PoseResult

CHAIN = MethodConfig(params={"root_source": "chain"})
TRACKED = (0, 1, 2, 4, 5, 16, 17, 18, 19)


def rot_err(q_a: np.ndarray, R_b: np.ndarray) -> float:
    return float(np.abs(quat_to_matrix(q_a) - R_b).max())


@pytest.fixture(scope="module")
def upright(tmp_path_factory):
    """Pelvis turns but stays upright; spine, neck, head follow the pelvis."""
    take = write_synth_session(tmp_path_factory.mktemp("u") / "s", duration_s=5.0)
    return take, load_pose_inputs(take.path)


@pytest.fixture(scope="module")
def bending(tmp_path_factory):
    """Pelvis pitches; the spine bends with imu-root's weights."""
    take = write_synth_session(tmp_path_factory.mktemp("b") / "s", duration_s=5.0, tilt=True,
                               spine="chain")
    return take, load_pose_inputs(take.path)


def test_imu_naive_exact_pose_and_fixed_root_offset(upright) -> None:
    take, inp = upright
    res = run_method("imu-naive", inp)
    assert isinstance(res, PoseResult) and res.method == "imu-naive" and res.valid.all()
    # every local rotation is the truth (untracked joints are identity in this motion)
    assert rot_err(res.body_quats, take.R_local) < 1e-9
    assert rot_err(res.T_world_root[:, :4], take.R_world_B[:, 0]) < 1e-9
    # root: straight below the CPF by the rest-pose CPF height above the pelvis
    d = naive_root_offset_m(inp.skeleton)
    P = rest_joints(inp.skeleton)
    assert d == pytest.approx(P[15, 1] + inp.skeleton.T_head_cpf[5])
    assert np.allclose(res.T_world_root[:, 4:], take.T_world_cpf[:, 4:] - [0, 0, d], atol=1e-9)
    # so every joint is off by the same horizontal vector: the CPF's forward offset
    shift = res.joints_world.astype(np.float64) - take.joints
    assert np.allclose(shift, shift[:, :1], atol=1e-5)
    assert np.allclose(shift[..., 2], 0.0, atol=1e-5)
    assert np.linalg.norm(shift[:, 0], axis=-1).min() > 0.02
    assert res.provenance["root_source"] == "fixed_offset"


def test_imu_root_chain_reproduces_true_pose(bending) -> None:
    take, inp = bending
    res = run_method("imu-root", inp, CHAIN)
    assert res.valid.all()
    assert np.abs(res.joints_world - take.joints).max() < 1e-5
    assert rot_err(res.body_quats, take.R_local) < 1e-9
    assert np.allclose(res.T_world_root[:, 4:], take.T_world_root[:, 4:], atol=1e-9)
    # forward kinematics of the result puts the CPF on the head trajectory
    J, G = fk_numpy(quat_to_matrix(res.T_world_root[:, :4]), res.T_world_root[:, 4:],
                    quat_to_matrix(res.body_quats), inp.skeleton.offsets_m)
    T_cpf = cpf_pose(G, J, inp.skeleton.T_head_cpf)
    assert np.allclose(T_cpf[:, 4:], take.T_world_cpf[:, 4:], atol=1e-9)
    assert res.provenance["root_source"] == "chain"


def test_imu_naive_is_worse_when_bending(bending) -> None:
    take, inp = bending
    err_naive = np.linalg.norm(run_method("imu-naive", inp).joints_world - take.joints, axis=-1)
    err_root = np.linalg.norm(run_method("imu-root", inp, CHAIN).joints_world - take.joints,
                              axis=-1)
    assert err_naive.mean() > 0.05 > 100 * err_root.mean()


def test_untracked_joints_are_canonical(bending) -> None:
    _, inp = bending
    res = run_method("imu-naive", inp)
    untracked = [j for j in range(1, 22) if j not in TRACKED]
    assert rot_err(res.body_quats[:, [j - 1 for j in untracked]], np.eye(3)) < 1e-12
    root = run_method("imu-root", inp, CHAIN)
    others = [j for j in untracked if j not in SPINE_CHAIN]
    assert rot_err(root.body_quats[:, [j - 1 for j in others]], np.eye(3)) < 1e-12


def test_invalid_frames_hold_nearest_valid_pose(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", duration_s=3.0, drop={1: (1.0, 1.5)})
    replace_head_valid(take, slice(60, 66))
    inp = load_pose_inputs(take.path)
    for method in ("imu-naive", "imu-root"):
        res = run_method(method, inp, CHAIN if method == "imu-root" else None)
        expect = inp.head_valid & inp.bone_valid[:, 0]
        assert np.array_equal(res.valid, expect) and not expect.all()
        assert np.isfinite(res.joints_world).all() and np.isfinite(res.body_quats).all()
        first_bad = int(np.flatnonzero(~expect)[0])
        assert np.array_equal(res.joints_world[first_bad], res.joints_world[first_bad - 1])
        assert (res.contacts[~expect] == 0).all()


def test_missing_limb_bone_follows_parent(tmp_path) -> None:
    take = write_synth_session(tmp_path / "s", duration_s=3.0, drop={4: (1.0, 1.6)})
    inp = load_pose_inputs(take.path)
    res = run_method("imu-naive", inp)
    gap = ~inp.bone_valid[:, 3]  # left forearm -> joint 18
    assert gap.any() and res.valid[gap].all()
    assert rot_err(res.body_quats[gap, 17], np.eye(3)) < 1e-12


def test_foot_contacts_height_and_speed() -> None:
    sk = default_skeleton(1.75)
    P = rest_joints(sk)
    T = 60
    floor = 0.3
    # rest pose standing on the floor (pelvis at its standing height), body y up -> world z
    J = np.broadcast_to(P[:, [0, 2, 1]] + [0, 0, floor + pelvis_height_m(sk)], (T, 22, 3)).copy()
    J[30:, 8] += [0, 0, 0.25]  # the right ankle lifted (still)
    J[:, 10, 0] += np.linspace(0, 2.0, T)  # the left foot slides at 1 m/s
    c = foot_contacts(J, floor, 30.0, sk)
    assert c.shape == (T, 21) and c.dtype == np.float32
    assert (c[:, 7 - 1] > 0.9).all()            # left ankle: on the floor, still
    assert (c[:29, 8 - 1] > 0.9).all() and (c[31:, 8 - 1] < 0.01).all()
    assert (c[1:-1, 10 - 1] < 0.01).all()       # sliding foot: not a contact
    assert (c[:, 11 - 1] > 0.9).all()
    others = [i for i in range(21) if i + 1 not in (7, 8, 10, 11)]
    assert (c[:, others] == 0).all()


def test_contacts_in_results_are_probabilities(upright) -> None:
    _, inp = upright
    res = run_method("imu-root", inp, CHAIN)
    assert res.contacts.min() >= 0 and res.contacts.max() <= 1
    assert (res.contacts[:, [0, 1, 2, 3, 4, 5, 8, 11, 12]] == 0).all()


def test_provenance(upright) -> None:
    _, inp = upright
    res = run_method("imu-root", inp, CHAIN.with_params(spine_weights=[0.2] * 5))
    p = res.provenance
    assert p["method"] == "imu-root" and p["calibration_versions"] == [1]
    assert p["input_digest"] == inp.input_digest()
    assert set(p["software"]) == {"roshi", "python", "numpy", "torch"}
    assert p["params"]["spine_weights"] == [0.2] * 5 and p["params"]["root_source"] == "chain"
    assert p["inputs"]["heading"]["yaw_deg"] == pytest.approx(35.0)


def test_bad_params(upright) -> None:
    _, inp = upright
    with pytest.raises(RoshiError, match="unknown parameter"):
        run_method("imu-naive", inp, MethodConfig(params={"bogus": 1}))
    with pytest.raises(RoshiError, match="spine_weights"):
        run_method("imu-root", inp, CHAIN.with_params(spine_weights=[1, 1]))
    with pytest.raises(RoshiError, match="root_source"):
        run_method("imu-root", inp, MethodConfig(params={"root_source": "magic"}))


def _fake_diffusion(monkeypatch, module) -> None:
    name = "roshi_engine.pose.methods.diffusion"
    monkeypatch.setitem(sys.modules, name, module)
    if module is None:
        monkeypatch.delattr(registry, "diffusion", raising=False)
    else:
        monkeypatch.setattr(registry, "diffusion", module, raising=False)


def test_imu_root_takes_egoallo_root_when_available(monkeypatch, upright) -> None:
    take, inp = upright
    fake = types.ModuleType("roshi_engine.pose.methods.diffusion")
    seen = {}

    def egoallo_root(inputs, config):
        seen["params"] = dict(config.params)
        T = take.T_world_root.copy()
        T[:, 4:] += [0.1, 0.0, 0.0]
        return T

    fake.egoallo_root = egoallo_root
    _fake_diffusion(monkeypatch, fake)
    res = run_method("imu-root", inp)  # default: egoallo when available
    assert res.provenance["root_source"] == "egoallo" and seen["params"] == {}
    assert np.allclose(res.T_world_root[:, 4:], take.T_world_root[:, 4:] + [0.1, 0, 0])
    # the rotation still comes from the pelvis IMU
    assert rot_err(res.T_world_root[:, :4], take.R_world_B[:, 0]) < 1e-9


def test_imu_root_falls_back_to_chain(monkeypatch, upright) -> None:
    _, inp = upright
    _fake_diffusion(monkeypatch, None)
    res = run_method("imu-root", inp)
    assert res.provenance["root_source"] == "chain"
    assert "not available" in res.provenance["root_source_note"]
    with pytest.raises(RoshiError, match="egoallo"):
        run_method("imu-root", inp, MethodConfig(params={"root_source": "egoallo"}))


def test_progress_and_cancel(upright) -> None:
    _, inp = upright
    seen = []
    run_method("imu-naive", inp, MethodConfig(progress=lambda f, m: seen.append((f, m))))
    assert seen[0][0] == 0.0 and seen[-1] == (1.0, "done")
    assert all(0 <= f <= 1 for f, _ in seen)
    with pytest.raises(MethodCancelled):
        run_method("imu-root", inp, MethodConfig(cancel=lambda: True))


# ---------------------------------------------------------------------------------------------
# registry


def test_registry_names_and_unknown() -> None:
    assert METHOD_NAMES == ("imu-naive", "imu-root", "roshi-opt", "egoallo", "roshi")
    with pytest.raises(RoshiError, match="unknown pose method 'nope'") as e:
        resolve_method("nope")
    assert "imu-naive" in str(e.value)
    assert callable(resolve_method("imu-naive")) and callable(resolve_method("imu-root"))


def test_registry_missing_module(monkeypatch) -> None:
    monkeypatch.setitem(registry.METHOD_MODULES, "roshi-opt",
                        "roshi_engine.pose.methods._not_there")
    with pytest.raises(MethodUnavailable) as e:
        resolve_method("roshi-opt")
    msg = str(e.value)
    assert "roshi-opt" in msg and "_not_there" in msg and "\n" not in msg
    assert not registry.method_available("roshi-opt")


def test_registry_missing_dependency(monkeypatch) -> None:
    fake_name = "roshi_engine.pose.methods._fake_dep"
    monkeypatch.setitem(registry.METHOD_MODULES, "roshi", fake_name)
    real_import = registry.importlib.import_module

    def imp(name, *a):
        if name == fake_name:
            raise ModuleNotFoundError("No module named 'somelib'", name="somelib")
        return real_import(name, *a)

    monkeypatch.setattr(registry.importlib, "import_module", imp)
    with pytest.raises(MethodUnavailable, match="somelib"):
        resolve_method("roshi")


@pytest.mark.parametrize("style", ["table", "named", "run2", "run3", "none"])
def test_registry_entry_point_conventions(monkeypatch, upright, style: str) -> None:
    _, inp = upright
    mod = types.ModuleType("roshi_engine.pose.methods._fake_opt")
    from roshi_engine.pose.methods.imu_baselines import run_imu_naive

    def run2(inputs, config):
        r = run_imu_naive(inputs, config)
        from dataclasses import replace
        return replace(r, method="roshi-opt")

    if style == "table":
        mod.METHODS = {"roshi-opt": run2}
    elif style == "named":
        mod.run_roshi_opt = run2
    elif style == "run2":
        mod.run = run2
    elif style == "run3":
        mod.run = lambda name, inputs, config: run2(inputs, config)
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(registry.METHOD_MODULES, "roshi-opt", mod.__name__)
    if style == "none":
        with pytest.raises(MethodUnavailable, match="no entry point"):
            resolve_method("roshi-opt")
        return
    assert run_method("roshi-opt", inp).method == "roshi-opt"


def test_registry_checks_result_label(monkeypatch, upright) -> None:
    _, inp = upright
    mod = types.ModuleType("roshi_engine.pose.methods._fake_bad")
    mod.run_roshi_opt = lambda inputs, config: run_method("imu-naive", inputs)
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(registry.METHOD_MODULES, "roshi-opt", mod.__name__)
    with pytest.raises(ValueError, match="labelled"):
        run_method("roshi-opt", inp)


def test_method_config() -> None:
    c = MethodConfig(params={"a": 1}, seed=3)
    assert c.with_params(b=2).params == {"a": 1, "b": 2} and c.params == {"a": 1}
    assert c.identity() != c.with_params(a=2).identity()
    assert c.identity() == MethodConfig(params={"a": 1}, seed=3, device="cpu").identity()
    with pytest.raises(RoshiError):
        MethodConfig(device="tpu")  # type: ignore[arg-type]
