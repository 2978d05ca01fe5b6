"""The npz export (`export.npz`), the format table (`export`), and pose result files."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.export import FORMATS, default_output, export_session
from roshi_engine.export.npz import EXPORT_KEYS, export_npz, read_export_npz
from roshi_engine.geometry.so3 import quat_slerp, random_quat
from roshi_engine.pose.result import (PoseResult, list_pose_results, load_pose_result,
                                      read_pose_npz, save_pose_result)

T0 = 1_760_000_000_000_000_000


def make_result(T: int = 31, method: str = "imu-root", seed: int = 0) -> PoseResult:
    rng = np.random.default_rng(seed)
    t = T0 + np.round(np.arange(T) * 1e9 / 30).astype(np.int64)
    root = np.concatenate([random_quat(rng, T), rng.normal(size=(T, 3))], axis=-1)
    root[:, :4] *= np.sign(root[:, :1])
    valid = np.ones(T, bool)
    valid[10:13] = False
    contacts = rng.uniform(size=(T, 21)).astype(np.float32)
    sk = default_skeleton(1.8)
    return PoseResult(t_ns=t, body_quats=random_quat(rng, (T, 21)), T_world_root=root,
                      joints_world=rng.normal(size=(T, 22, 3)).astype(np.float32),
                      contacts=contacts, valid=valid, skeleton=sk, method=method,
                      provenance={"method": method, "params": {"x": 1}, "input_digest": "abc",
                                  "created_utc_ns": time.time_ns(), "nan": float("nan")})


def test_pose_result_round_trip(tmp_path: Path) -> None:
    res = make_result()
    path = save_pose_result(tmp_path, res)
    assert path == tmp_path / "pose" / "imu-root" / "pose.npz"
    prov = json.loads((path.parent / "provenance.json").read_text())
    assert prov["input_digest"] == "abc" and prov["nan"] is None
    back = load_pose_result(tmp_path, "imu-root")
    for k in ("t_ns", "body_quats", "T_world_root", "joints_world", "contacts", "valid"):
        a, b = getattr(res, k), getattr(back, k)
        assert a.dtype == b.dtype and np.array_equal(a, b), k
    assert np.array_equal(back.skeleton.offsets_m, res.skeleton.offsets_m)
    assert back.skeleton.height_m == 1.8 and back.method == "imu-root"
    assert back.provenance["params"] == {"x": 1}
    with np.load(path, allow_pickle=False) as z:  # no pickle needed anywhere
        assert str(z["format"]) == "roshi-pose"


def test_load_most_recent_and_missing(tmp_path: Path) -> None:
    with pytest.raises(InputFileError, match="roshi process"):
        load_pose_result(tmp_path)
    a = make_result(method="imu-naive")
    save_pose_result(tmp_path, a)
    b = make_result(method="imu-root", seed=1)
    b = replace(b, provenance={**b.provenance, "created_utc_ns": a.provenance["created_utc_ns"]
                               + 10})
    save_pose_result(tmp_path, b)
    assert [e["method"] for e in list_pose_results(tmp_path)] == ["imu-naive", "imu-root"]
    assert load_pose_result(tmp_path).method == "imu-root"
    with pytest.raises(InputFileError, match="--method roshi"):
        load_pose_result(tmp_path, "roshi")


def test_pose_npz_validation(tmp_path: Path) -> None:
    p = tmp_path / "bad.npz"
    np.savez(p, format=np.array("roshi-pose"), t_ns=np.zeros(3, np.int64))
    with pytest.raises(InputFileError) as e:
        read_pose_npz(p)
    assert "body_quats" in str(e.value)
    with pytest.raises(ValueError):
        PoseResult(t_ns=np.zeros(2, np.int64), body_quats=np.zeros((2, 20, 4)),
                   T_world_root=np.zeros((2, 7)), joints_world=np.zeros((2, 22, 3)),
                   contacts=np.zeros((2, 21)), valid=np.ones(2, bool),
                   skeleton=default_skeleton(), method="x")


def test_export_round_trip_at_native_rate(tmp_path: Path) -> None:
    res = make_result()
    save_pose_result(tmp_path, res)
    out = export_npz(tmp_path, tmp_path / "out" / "take.npz", fps=30.0)
    e = read_export_npz(out)
    assert set(e) == set(EXPORT_KEYS)
    assert np.array_equal(e["timestamps_ns"], res.t_ns)
    assert e["joints_world"].dtype == np.float32
    assert np.array_equal(e["joints_world"], res.joints_world)
    assert np.array_equal(e["T_world_root"], res.T_world_root)
    assert np.array_equal(e["body_quats"], res.body_quats)
    assert np.array_equal(e["contacts"], res.contacts) and np.array_equal(e["valid"], res.valid)
    assert np.array_equal(e["betas"], np.zeros(16))
    assert np.allclose(e["bone_lengths"], res.skeleton.bone_lengths)
    m = e["metadata"]
    assert m["method"] == "imu-root" and m["fps"] == pytest.approx(30.0, rel=1e-6)
    assert m["provenance"]["input_digest"] == "abc" and len(m["joint_names"]) == 22
    with np.load(out, allow_pickle=False) as z:  # metadata: a 0-d unicode array
        assert z["metadata"].shape == () and z["metadata"].dtype.kind == "U"
        json.loads(str(z["metadata"]))


def test_export_resamples(tmp_path: Path) -> None:
    res = make_result(T=31)
    save_pose_result(tmp_path, res)
    up = read_export_npz(export_npz(tmp_path, tmp_path / "60.npz", fps=60.0))
    t = up["timestamps_ns"]
    assert t.shape == (61,) and t[0] == res.t_ns[0]
    assert np.allclose(np.diff(t), 1e9 / 60, atol=1)
    # even frames are the source frames
    assert np.allclose(up["joints_world"][::2], res.joints_world, atol=1e-6)
    assert np.allclose(np.abs(np.sum(up["body_quats"][::2] * res.body_quats, -1)), 1, atol=1e-9)
    # odd frames: slerp for rotations, linear for positions
    mid_q = quat_slerp(res.body_quats[4], res.body_quats[5], np.full(21, 0.5))
    assert np.allclose(np.abs(np.sum(up["body_quats"][9] * mid_q, -1)), 1, atol=1e-6)
    mid_root = quat_slerp(res.T_world_root[4, :4], res.T_world_root[5, :4], 0.5)
    assert abs(abs(np.dot(up["T_world_root"][9, :4], mid_root)) - 1) < 1e-6
    assert np.allclose(up["T_world_root"][9, 4:], res.T_world_root[4:6, 4:].mean(0))
    assert np.allclose(up["joints_world"][9], res.joints_world[4:6].mean(0), atol=1e-6)
    # nearest for valid and contacts
    assert np.array_equal(up["valid"][::2], res.valid)
    assert np.array_equal(up["contacts"][::2], res.contacts)
    assert np.array_equal(up["contacts"][9], res.contacts[4])   # u = 0.5 -> the earlier frame
    down = read_export_npz(export_npz(tmp_path, tmp_path / "10.npz", fps=10.0))
    assert down["timestamps_ns"].shape == (11,)
    assert np.allclose(down["joints_world"], res.joints_world[::3], atol=1e-6)
    assert np.array_equal(down["valid"], res.valid[::3])
    assert down["metadata"]["fps"] == 10.0 and down["metadata"]["source_rate_hz"] == \
        pytest.approx(30.0, rel=1e-6)


def test_read_export_validation(tmp_path: Path) -> None:
    save_pose_result(tmp_path, make_result())
    good = dict(np.load(export_npz(tmp_path, tmp_path / "g.npz"), allow_pickle=False))
    bad = dict(good)
    del bad["contacts"]
    np.savez(tmp_path / "b1.npz", **bad)
    with pytest.raises(InputFileError) as e:
        read_export_npz(tmp_path / "b1.npz")
    assert "contacts" in str(e.value) and "\n" not in str(e.value)
    bad = dict(good, joints_world=good["joints_world"][:, :21])
    np.savez(tmp_path / "b2.npz", **bad)
    with pytest.raises(InputFileError, match="joints_world"):
        read_export_npz(tmp_path / "b2.npz")
    bad = dict(good, metadata=np.array("{not json"))
    np.savez(tmp_path / "b3.npz", **bad)
    with pytest.raises(InputFileError, match="metadata"):
        read_export_npz(tmp_path / "b3.npz")
    np.savez(tmp_path / "b4.npz", **dict(good, metadata=np.array([{"a": 1}], dtype=object)))
    with pytest.raises(InputFileError, match="metadata"):
        read_export_npz(tmp_path / "b4.npz")


def test_format_table_and_default_output(tmp_path: Path) -> None:
    assert "npz" in FORMATS
    save_pose_result(tmp_path, make_result(method="imu-naive"))
    path = export_session(tmp_path, "npz", fps=15.0)
    assert path == default_output(tmp_path, "npz", "imu-naive") == \
        tmp_path / "exports" / "imu-naive.npz"
    assert read_export_npz(path)["metadata"]["fps"] == 15.0
    with pytest.raises(RoshiError, match="unknown export format"):
        export_session(tmp_path, "fbx")
    with pytest.raises(RoshiError, match="fps"):
        export_npz(tmp_path, tmp_path / "x.npz", fps=0.0)
