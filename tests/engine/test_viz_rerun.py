"""Session → .rrd: a real recorded take (9 trackers × 2 s, gyro, a marker, a gap) and a head
trajectory import, written with `write_session_rrd` and read back with Rerun's RrdReader."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
import rerun as rr

from roshi_engine.aria.head import HeadTrajectory, head_to_table
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.geometry.so3 import quat_normalize
from roshi_engine.link.profile import reference_profile
from roshi_engine.link.samples import SampleBatch
from roshi_engine.session.manifest import read_manifest
from roshi_engine.session.recorder import SessionRecorder
from roshi_engine.viz import rerun_session
from roshi_engine.viz.rerun_session import (rolling_rate_hz, spawn_viewer, view_session,
                                            write_session_rrd)

T0 = 1_800_000_000_000_000_000
MS = 1_000_000
RATE = 100
N_PER = 2 * RATE  # 2 s at 100 Hz
GAP_TID = 4  # this tracker loses 0.50 s .. 0.99 s
GAP_K = np.arange(50, 100)


def _expected_counts(profile) -> dict[str, int]:
    return {seg: (N_PER - GAP_K.size if tid == GAP_TID else N_PER)
            for tid, seg in profile.trackers.items()}


def _quats(rng: np.random.Generator, tid: int, k: np.ndarray) -> np.ndarray:
    """Deterministic, distinct, non-symmetric unit wxyz quaternions per (tracker, sample)."""
    q = np.stack([1.0 + 0 * k, 0.01 * k, 0.002 * tid * np.ones_like(k, float), 0.3 + 0 * k],
                 axis=1).astype(np.float64)
    return quat_normalize(q)


@pytest.fixture(scope="module")
def take(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("viz")
    profile = reference_profile()
    clock = {"t": 0}
    rec = SessionRecorder.create(root / "take", profile=profile, protocol="binary", port="sim",
                                 timestamps={"method": "device"}, clock=lambda: clock["t"],
                                 utc_clock=lambda: T0 - 50 * MS)
    rng = np.random.default_rng(7)
    inputs: dict[str, dict[str, np.ndarray]] = {}
    for tid, seg in profile.trackers.items():
        k = np.arange(N_PER)
        if tid == GAP_TID:
            k = np.setdiff1d(k, GAP_K)
        inputs[seg] = {"k": k, "q": _quats(rng, tid, k),
                       "gyro": rng.normal(0.0, 1.0, (k.size, 3)).astype(np.float32)}
    for lo in range(0, N_PER, 10):  # 100 ms chunks, as the capture loop writes them
        for tid, seg in profile.trackers.items():
            d = inputs[seg]
            sel = np.nonzero((d["k"] >= lo) & (d["k"] < lo + 10))[0]
            if not sel.size:
                continue
            b = SampleBatch.empty(sel.size)
            b.tracker_id[:] = tid
            b.seq[:] = d["k"][sel]
            t = T0 + d["k"][sel] * 10 * MS + tid * 1000
            b.t_arrival_ns[:] = t + 2 * MS
            b.t_utc_ns[:] = t
            b.quat_wxyz[:] = d["q"][sel]
            b.gyro_rps[:] = d["gyro"][sel]
            b.battery_pct[:] = 90.0 - lo / 100
            rec.write_samples(b)
        clock["t"] += 100 * MS
        rec.tick()
    rec.marker("jump", T0 + 1200 * MS)
    rec.event("gap", T0 + 1000 * MS, tracker_id=GAP_TID, start_ns=T0 + 490 * MS,
              end_ns=T0 + 1000 * MS)
    rec.close()
    session = root / "take"
    # head trajectory import: 30 Hz over the take, the middle third invalid
    m = 60
    t_head = T0 + np.round(np.arange(m) * 1e9 / 30).astype(np.int64)
    T = np.zeros((m, 7))
    T[:, :4] = quat_normalize(np.stack([np.ones(m), np.zeros(m), 0.01 * np.arange(m),
                                        0.2 * np.ones(m)], axis=1))
    T[:, 4] = 0.01 * np.arange(m)
    T[:, 6] = 1.6
    valid = np.ones(m, bool)
    valid[20:30] = False
    T[~valid] = np.nan
    head = HeadTrajectory(t_head, T, np.where(valid, 0.9, 0.0).astype(np.float32), valid,
                          "tum", 30.0, 0.05)
    (session / "imports" / "tum").mkdir(parents=True)
    with pa.OSFile(str(session / "imports" / "tum" / "head_trajectory.arrow"), "wb") as f:
        table = head_to_table(head)
        with pa.ipc.new_file(f, table.schema) as w:
            w.write_table(table)
    out = write_session_rrd(session)
    return {"session": session, "rrd": out, "inputs": inputs, "profile": profile,
            "head": head, "id": read_manifest(session)["id"]}


def _chunks(path: Path) -> dict[str, list]:
    by_path: dict[str, list] = {}
    for c in rr.experimental.RrdReader(path).stream().to_chunks():
        by_path.setdefault(c.entity_path, []).append(c)
    return by_path


def _column(chunks: list, name: str) -> list:
    """Rows of one component column over all (non-static) chunks of an entity, by sample."""
    rows = []
    for c in chunks:
        if c.is_static:
            continue
        rb = c.to_record_batch()
        if name not in rb.schema.names:
            continue
        d = rb.to_pydict()
        order = d["sample"] if "sample" in d else list(range(rb.num_rows))
        rows += [(o, v) for o, v in zip(order, d[name])]
    return [v for _, v in sorted(rows, key=lambda r: r[0])]


def _time_rows(chunks: list) -> int:
    return sum(c.num_rows for c in chunks if not c.is_static)


def test_default_path_and_recording_identity(take):
    rrd = take["rrd"]
    assert rrd == take["session"] / "viz" / "session.rrd" and rrd.is_file()
    assert not rrd.with_name("session.rrd.partial").exists()
    reader = rr.experimental.RrdReader(rrd)
    (rec,) = reader.recordings()
    assert rec.application_id == "roshi" and rec.recording_id == take["id"]


def test_entity_paths_and_row_counts(take):
    by_path = _chunks(take["rrd"])
    for seg, n in _expected_counts(take["profile"]).items():
        base = f"/world/trackers/{seg}/R_Wi_S"
        assert base in by_path, base
        assert _time_rows(by_path[base]) == n
        timelines = {t for c in by_path[base] if not c.is_static for t in c.timeline_names}
        assert {"utc", "sample"} <= timelines
        for axis in "xyz":
            assert _time_rows(by_path[f"/plots/{seg}/gyro/{axis}"]) == n
        assert _time_rows(by_path[f"/plots/{seg}/rate_hz"]) == n - 1  # first has no rate
        assert _time_rows(by_path[f"/plots/{seg}/battery_pct"]) == n
        assert f"/plots/{seg}/accel/x" not in by_path  # not recorded: all NaN
    for static in ("/info/manifest", "/info/hardware_profile"):
        assert all(c.is_static for c in by_path[static])
    manifest_text = str(by_path["/info/manifest"][0].to_record_batch().to_pydict())
    assert take["id"] in manifest_text


def test_rotations_are_xyzw_and_match_input(take):
    by_path = _chunks(take["rrd"])
    for seg, d in take["inputs"].items():
        got = np.array([r[0] for r in _column(by_path[f"/world/trackers/{seg}/R_Wi_S"],
                                              "Transform3D:quaternion")], np.float64)
        want_xyzw = d["q"][:, [1, 2, 3, 0]]
        assert got.shape == want_xyzw.shape
        np.testing.assert_allclose(got, want_xyzw, atol=1e-6)  # float32 in rerun
        gx = np.array(_column(by_path[f"/plots/{seg}/gyro/x"], "Scalars:scalars"))
        np.testing.assert_allclose(gx[:, 0], d["gyro"][:, 0], rtol=1e-6)


def test_utc_timeline_is_sample_time(take):
    by_path = _chunks(take["rrd"])
    chunks = [c for c in by_path["/world/trackers/pelvis/R_Wi_S"] if not c.is_static]
    utc = np.concatenate([c.to_record_batch().column("utc").cast(pa.int64()).to_numpy()
                          for c in chunks])
    tid = take["profile"].tracker_id("pelvis")
    np.testing.assert_array_equal(np.sort(utc), T0 + np.arange(N_PER) * 10 * MS + tid * 1000)


def test_events_gap_and_marker(take):
    by_path = _chunks(take["rrd"])
    markers = str([c.to_record_batch().to_pydict() for c in by_path["/events/markers"]])
    assert "jump" in markers
    logged = by_path["/events/gaps/logged"][0].to_record_batch()
    assert logged.column("utc").cast(pa.int64()).to_pylist() == [T0 + 490 * MS]
    detected = [c.to_record_batch() for c in by_path["/events/gaps/detected"]]
    assert sum(b.num_rows for b in detected) == 1  # only the gap tracker
    seg = take["profile"].segment(GAP_TID)
    assert seg in str(detected[0].to_pydict())
    assert "start" in str([c.to_record_batch().to_pydict() for c in by_path["/events/log"]])


def test_head_trajectory_valid_rows_only(take):
    by_path = _chunks(take["rrd"])
    head = take["head"]
    chunks = by_path["/world/glasses/cpf"]
    q = np.array([r[0] for r in _column(chunks, "Transform3D:quaternion")])
    t = np.array([r[0] for r in _column(chunks, "Transform3D:translation")])
    assert q.shape == (int(head.valid.sum()), 4)
    np.testing.assert_allclose(q, head.Ts_world_cpf[head.valid][:, [1, 2, 3, 0]], atol=1e-6)
    np.testing.assert_allclose(t, head.Ts_world_cpf[head.valid][:, 4:], atol=1e-6)
    assert "/world/glasses/path" in by_path


def test_blueprint_present(take):
    reader = rr.experimental.RrdReader(take["rrd"])
    (bp,) = reader.blueprints()
    assert bp.application_id == "roshi"
    views: dict[str, set[str]] = {}
    for c in reader.stream(store=bp).to_chunks():
        d = c.to_record_batch().to_pydict()
        for kind, origin in zip(d.get("ViewBlueprint:class_identifier", []),
                                d.get("ViewBlueprint:space_origin", [])):
            views.setdefault(kind[0], set()).add(origin[0])
    assert views["3D"] == {"world"}
    assert views["TimeSeries"] == {f"plots/{s}" for s in take["profile"].trackers.values()}
    assert views["TextLog"] == {"events"}
    assert views["TextDocument"] == {"info/manifest", "info/hardware_profile"}


def test_file_opens_again_and_rewrite_is_stable(take, tmp_path):
    out = write_session_rrd(take["session"], tmp_path / "again.rrd")
    a = {p: _time_rows(c) for p, c in _chunks(out).items()}
    b = {p: _time_rows(c) for p, c in _chunks(take["rrd"]).items()}
    assert a == b
    assert len(rr.experimental.RrdReader(out).store()) > 0  # footer/manifest present


def test_view_session_without_viewer(take, tmp_path):
    out = view_session(take["session"], tmp_path / "v.rrd", viewer=False)
    assert out == tmp_path / "v.rrd" and out.is_file()


def test_out_path_is_folder(take, tmp_path):
    with pytest.raises(RoshiError, match="is a folder"):
        write_session_rrd(take["session"], tmp_path)


def test_not_a_session(tmp_path):
    with pytest.raises(RoshiError):
        write_session_rrd(tmp_path / "nope")


def test_bad_video_names_file(take, tmp_path):
    session = tmp_path / "copy"
    shutil.copytree(take["session"], session)
    folder = session / "imports" / "tum"
    (folder / "video.mp4").write_bytes(b"not an mp4 at all")
    table = pa.table({"frame_index": pa.array([0, 1], pa.int64()),
                      "t_utc_ns": pa.array([T0, T0 + 33 * MS], pa.int64())})
    with pa.OSFile(str(folder / "rgb_frames.arrow"), "wb") as f:
        with pa.ipc.new_file(f, table.schema) as w:
            w.write_table(table)
    with pytest.raises(InputFileError, match="video.mp4"):
        write_session_rrd(session, tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "x.rrd.partial").exists()


def test_spawn_viewer_not_found(take, tmp_path, monkeypatch):
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.setattr(sys, "executable", str(empty / "python"))
    assert rerun_session.find_viewer() is None
    with pytest.raises(RoshiError, match="no 'rerun' viewer"):
        spawn_viewer(take["rrd"])


def test_spawn_viewer_no_display(take, monkeypatch):
    if not sys.platform.startswith("linux"):
        pytest.skip("display detection is for X11/Wayland")
    if rerun_session.find_viewer() is None:
        pytest.skip("no rerun executable installed")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RoshiError, match="no display"):
        spawn_viewer(take["rrd"])


def test_spawn_viewer_missing_file(tmp_path):
    with pytest.raises(RoshiError, match="no such file"):
        spawn_viewer(tmp_path / "none.rrd")


def test_rolling_rate():
    t = np.arange(30, dtype=np.int64) * 10 * MS
    r = rolling_rate_hz(t)
    assert np.isnan(r[0])
    np.testing.assert_allclose(r[1:], 100.0)
    t2 = t.copy()
    t2[15:] += 500 * MS  # a 0.5 s hole lowers the windowed rate after it
    assert rolling_rate_hz(t2)[15] < 50.0
    assert rolling_rate_hz(np.array([5], np.int64)).shape == (1,)


def test_no_global_recording_left_behind(take, tmp_path):
    write_session_rrd(take["session"], tmp_path / "g.rrd")
    assert rr.get_global_data_recording() is None
    assert rr.get_thread_local_data_recording() is None


def test_body_motion_is_logged_per_method(tmp_path):
    from roshi_engine.body.fk import fk_numpy
    from roshi_engine.body.skeleton import default_skeleton
    from roshi_engine.pose.result import PoseResult, save_pose_result
    session = tmp_path / "take"
    rec = SessionRecorder.create(session, profile=reference_profile(), protocol="binary", port="sim",
                                 timestamps={})
    rec.close()
    sk = default_skeleton(1.7)
    T = 12
    R_loc = np.broadcast_to(np.eye(3), (T, 21, 3, 3))
    t_root = np.stack([np.linspace(0, 1, T), np.zeros(T), np.full(T, 0.95)], axis=1)
    J, _ = fk_numpy(np.broadcast_to(np.eye(3), (T, 3, 3)), t_root, R_loc, sk.offsets_m)
    valid = np.ones(T, bool)
    valid[3] = False
    q = np.zeros((T, 21, 4))
    q[..., 0] = 1
    res = PoseResult(t_ns=T0 + np.arange(T) * 33 * MS, body_quats=q,
                     T_world_root=np.concatenate([np.tile([1.0, 0, 0, 0], (T, 1)), t_root], axis=1),
                     joints_world=J, contacts=np.zeros((T, 21)), valid=valid, skeleton=sk,
                     method="imu-naive", provenance={})
    save_pose_result(session, res)
    out = write_session_rrd(session)
    by_path = _chunks(out)
    assert _time_rows(by_path["/world/body/imu-naive/bones"]) == T - 1
    pts = _column(by_path["/world/body/imu-naive/joints"], "Points3D:positions")
    assert len(pts) == T - 1 and len(pts[0]) == 22
    np.testing.assert_allclose(np.array(pts[0]), J[0], atol=1e-6)
    assert _time_rows(by_path["/world/body/imu-naive/pelvis"]) == T - 1
