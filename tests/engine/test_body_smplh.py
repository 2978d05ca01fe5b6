"""SMPL-H loader (`body.smplh`) on a tiny fake model with the real key layout and shapes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roshi_engine.body.fk import cpf_pose, fk_numpy
from roshi_engine.body.smplh import CPF_VERTICES, SMPLH_KEYS, SmplhModel
from roshi_engine.body.topology import PARENTS
from roshi_engine.errors import InputFileError

V, J = 6890, 52
HAND_PARENTS = [20] * 15 + [21] * 15  # hand joints hang off the wrists (layout only)


def fake_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    v = rng.normal(scale=0.3, size=(V, 3))
    Jr = np.zeros((J, V))
    for j in range(J):  # each joint: the mean of 4 vertices
        Jr[j, rng.choice(V, 4, replace=False)] = 0.25
    kt = np.zeros((2, J), np.int64)
    kt[0] = [4294967295] + list(PARENTS[1:]) + HAND_PARENTS  # uint32 -1 as in the real file
    kt[1] = np.arange(J)
    return {"v_template": v, "shapedirs": rng.normal(scale=0.01, size=(V, 3, 16)),
            "J_regressor": Jr, "kintree_table": kt, "weights": np.zeros((V, J), np.float32),
            "posedirs": np.zeros((V, 3, 9), np.float32),
            "f": rng.integers(0, V, size=(20, 3)).astype(np.uint32)}


@pytest.fixture
def model_path(tmp_path: Path) -> Path:
    p = tmp_path / "SMPLH_NEUTRAL.npz"
    np.savez(p, **fake_arrays(), hands_mean=np.zeros(45))  # extra keys are ignored
    return p


def test_load_and_rest_joints(model_path: Path) -> None:
    a = fake_arrays()
    m = SmplhModel.load(model_path)
    assert m.num_vertices == V and m.num_joints == J and m.parents[0] == -1
    betas = np.linspace(-1, 1, 16)
    v = a["v_template"] + np.einsum("vcb,b->vc", a["shapedirs"], betas)
    want = np.stack([v[np.flatnonzero(a["J_regressor"][j])].mean(0) for j in range(22)])
    assert np.allclose(m.joints_rest(betas), want)
    assert np.allclose(m.joints_rest(), np.stack(
        [a["v_template"][np.flatnonzero(a["J_regressor"][j])].mean(0) for j in range(22)]))
    assert m.joints_rest(betas[:10]).shape == (22, 3)  # fewer betas: zero-padded


def test_skeleton_offsets_and_cpf(model_path: Path) -> None:
    a = fake_arrays()
    m = SmplhModel.load(model_path)
    betas = np.full(16, 0.5)
    sk = m.skeleton(betas)
    Jt = m.joints_rest(betas)
    assert sk.source == "smplh" and np.array_equal(sk.betas, betas)
    for j in range(1, 22):
        assert np.allclose(sk.offsets_m[j], Jt[j] - Jt[PARENTS[j]])
    v = a["v_template"] + a["shapedirs"] @ betas
    eyes = (0.5 * (v[6260] + v[6262]) + 0.5 * (v[2800] + v[2802])) / 2
    assert np.allclose(sk.T_head_cpf[:4], [1, 0, 0, 0])
    assert np.allclose(sk.T_head_cpf[4:], eyes - Jt[15])
    assert sk.height_m == pytest.approx(v[:, 1].max() - v[:, 1].min())
    # forward kinematics of the rest pose from the pelvis joint gives back the joints and CPF
    I = np.eye(3)
    joints, G = fk_numpy(I, Jt[0], np.broadcast_to(I, (21, 3, 3)), sk.offsets_m)
    assert np.allclose(joints, Jt)
    assert np.allclose(cpf_pose(G, joints, sk.T_head_cpf)[4:], m.cpf_rest(betas))
    assert tuple(CPF_VERTICES) == (6260, 6262, 2800, 2802)


@pytest.mark.parametrize("key", SMPLH_KEYS)
def test_missing_key(tmp_path: Path, key: str) -> None:
    a = fake_arrays()
    del a[key]
    p = tmp_path / "m.npz"
    np.savez(p, **a)
    with pytest.raises(InputFileError) as e:
        SmplhModel.load(p)
    assert f"'{key}'" in str(e.value) and str(p) in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("key,bad", [
    ("v_template", np.zeros((100, 3))),
    ("shapedirs", np.zeros((V, 3, 10))),
    ("J_regressor", np.zeros((21, V))),
    ("kintree_table", np.zeros((2, 40), np.int64)),
    ("weights", np.zeros((V, 3))),
    ("posedirs", np.zeros((V, 9))),
    ("f", np.zeros((10, 4), np.int64)),
])
def test_wrong_shapes(tmp_path: Path, key: str, bad: np.ndarray) -> None:
    a = fake_arrays()
    a[key] = bad
    p = tmp_path / "m.npz"
    np.savez(p, **a)
    with pytest.raises(InputFileError, match=key):
        SmplhModel.load(p)


def test_wrong_tree_and_pickle_and_missing_file(tmp_path: Path) -> None:
    a = fake_arrays()
    a["kintree_table"][0, 5] = 3
    np.savez(tmp_path / "tree.npz", **a)
    with pytest.raises(InputFileError, match="SMPL tree"):
        SmplhModel.load(tmp_path / "tree.npz")
    a = fake_arrays()
    a["f"] = np.array([{"x": 1}], dtype=object)
    np.savez(tmp_path / "obj.npz", **a)
    with pytest.raises(InputFileError, match="f"):
        SmplhModel.load(tmp_path / "obj.npz")
    with pytest.raises(InputFileError, match="no such SMPL-H"):
        SmplhModel.load(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputFileError, match="readable"):
        SmplhModel.load(tmp_path / "junk.npz")
