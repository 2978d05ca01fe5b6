"""MCAP export: ROS 2 schemas/encodings, and every topic read back with mcap-ros2-support's own
reader (`mcap_ros2.reader.read_ros2_messages`) and with `read_mcap_export`, on arrays and on a
recorded session (tracker samples, head trajectory import, marker, pose result)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from mcap.reader import make_reader

from roshi_engine.aria.head import HeadTrajectory, head_to_table
from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.body.topology import JOINT_NAMES, PARENTS
from roshi_engine.errors import InputFileError
from roshi_engine.export import export_session
from roshi_engine.export.formats.mcap_export import (MSGDEFS, HeadPoses, ImuStream, imu_topic,
                                                     read_mcap_export, write_mcap)
from roshi_engine.export.formats.motion import BodyMotion
from roshi_engine.geometry.so3 import (geodesic_distance, quat_apply, quat_multiply,
                                       quat_normalize, random_quat)
from roshi_engine.link.profile import reference_profile
from roshi_engine.link.samples import SampleBatch
from roshi_engine.session.recorder import SessionRecorder

with warnings.catch_warnings():   # the module warns that it is deprecated on import
    warnings.simplefilter("ignore", DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

T0 = 1_800_000_000_000_000_000
MS = 1_000_000


def _motion(T: int = 12, invalid: tuple[int, ...] = ()) -> BodyMotion:
    rng = np.random.default_rng(3)
    sk = default_skeleton(1.7)
    bq = random_quat(rng, (T, 21))
    root = np.concatenate([random_quat(rng, (T,)), rng.normal(size=(T, 3))], axis=1)
    # joints by FK (tree of quaternions), in numpy
    Rq = [root[:, :4]]
    p = [root[:, 4:]]
    for j in range(1, 22):
        Rq.append(quat_multiply(Rq[PARENTS[j]], bq[:, j - 1]))
        p.append(p[PARENTS[j]] + quat_apply(Rq[PARENTS[j]], sk.offsets_m[j]))
    valid = np.ones(T, bool)
    valid[list(invalid)] = False
    return BodyMotion(t_ns=T0 + np.arange(T) * 33 * MS, body_quats=bq, T_world_root=root,
                      joints_world=np.stack(p, axis=1), offsets_m=sk.offsets_m,
                      contacts=rng.uniform(size=(T, 21)).astype(np.float32), valid=valid,
                      method="roshi")


def _fk_from_tf(transforms) -> np.ndarray:
    """Joint positions from one TFMessage (world -> pelvis, parent -> child)."""
    pose: dict[str, tuple[np.ndarray, np.ndarray]] = {"world": (np.array([1.0, 0, 0, 0]),
                                                                np.zeros(3))}
    for tr in transforms:       # parents come first
        q_p, t_p = pose[tr.header.frame_id]
        r = tr.transform.rotation
        v = tr.transform.translation
        q = np.array([r.w, r.x, r.y, r.z])
        pose[tr.child_frame_id] = (quat_multiply(q_p, q),
                                   t_p + quat_apply(q_p, np.array([v.x, v.y, v.z])))
    return np.stack([pose[n][1] for n in JOINT_NAMES])


def test_msgdefs_are_concatenated_ros2msg():
    imu = MSGDEFS["sensor_msgs/msg/Imu"]
    assert imu.startswith("std_msgs/Header header\n")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion",
                "geometry_msgs/Vector3"):
        assert f"\nMSG: {dep}\n" in imu
    assert "MSG: geometry_msgs/TransformStamped" in MSGDEFS["tf2_msgs/msg/TFMessage"]


def test_write_and_read_back_with_mcap_ros2(tmp_path):
    m = _motion(invalid=(4,))
    rng = np.random.default_rng(1)
    n = 25
    gyro = rng.normal(size=(n, 3)).astype(np.float32)
    gyro[3] = np.nan
    imu = {"pelvis": ImuStream(T0 + np.arange(n) * 10 * MS, quat_normalize(rng.normal(size=(n, 4))),
                               gyro, np.full((n, 3), 9.8, np.float32),
                               np.full(n, np.nan, np.float32)),
           "left_shin": ImuStream(T0 + 5 * MS + np.arange(3) * 10 * MS,
                                  quat_normalize(rng.normal(size=(3, 4))),
                                  np.zeros((3, 3)), np.zeros((3, 3)),
                                  np.full(3, 0.05, np.float32))}
    head_T = np.concatenate([random_quat(rng, (8,)), rng.normal(size=(8, 3))], axis=1)
    head_valid = np.ones(8, bool)
    head_valid[2] = False
    head = HeadPoses(T0 + np.arange(8) * 33 * MS, head_T, head_valid)
    counts = write_mcap(tmp_path / "t.mcap", motion=m, imu=imu, head=head,
                        markers=[{"t_utc_ns": T0 + 100 * MS, "label": "walk"}],
                        metadata={"session_id": "abc"})
    assert counts == {"/tf": 11, "/body/joints": 11, "/body/contacts": 11, "/head/pose": 7,
                      imu_topic("pelvis"): 25, imu_topic("left_shin"): 3, "/markers": 1}
    assert not (tmp_path / "t.mcap.tmp").exists()

    # the file: ros2 profile, ros2msg schemas, cdr messages
    with open(tmp_path / "t.mcap", "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == "ros2"
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert topics["/tf"] == "tf2_msgs/msg/TFMessage"
    assert topics["/trackers/pelvis/imu"] == "sensor_msgs/msg/Imu"
    assert topics["/head/pose"] == "geometry_msgs/msg/PoseStamped"

    # body: /tf tree reproduces the joints; PoseArray carries them directly
    valid_idx = np.flatnonzero(m.valid)
    tf = list(read_ros2_messages(tmp_path / "t.mcap", topics=["/tf"]))
    assert [x.log_time_ns for x in tf] == list(m.t_ns[valid_idx])
    for x, i in zip(tf, valid_idx):
        st = x.ros_msg.transforms[0].header.stamp
        assert st.sec * 10**9 + st.nanosec == m.t_ns[i]
        assert len(x.ros_msg.transforms) == 22
        np.testing.assert_allclose(_fk_from_tf(x.ros_msg.transforms), m.joints_world[i],
                                   atol=1e-9)
    pa_msgs = list(read_ros2_messages(tmp_path / "t.mcap", topics=["/body/joints"]))
    got = np.array([[[p.position.x, p.position.y, p.position.z] for p in x.ros_msg.poses]
                    for x in pa_msgs])
    np.testing.assert_array_equal(got, m.joints_world[valid_idx])
    assert pa_msgs[0].ros_msg.header.frame_id == "world"

    # trackers
    imu_msgs = list(read_ros2_messages(tmp_path / "t.mcap", topics=[imu_topic("pelvis")]))
    assert [x.log_time_ns for x in imu_msgs] == list(imu["pelvis"].t_ns)
    q = np.array([[x.ros_msg.orientation.w, x.ros_msg.orientation.x, x.ros_msg.orientation.y,
                   x.ros_msg.orientation.z] for x in imu_msgs])
    np.testing.assert_array_equal(q, imu["pelvis"].quat_wxyz)
    assert imu_msgs[3].ros_msg.angular_velocity_covariance[0] == -1.0     # missing gyro
    assert imu_msgs[2].ros_msg.angular_velocity_covariance[0] == 0.0
    assert imu_msgs[2].ros_msg.angular_velocity.x == pytest.approx(float(gyro[2, 0]))
    assert imu_msgs[0].ros_msg.linear_acceleration.z == pytest.approx(9.8, rel=1e-6)
    assert imu_msgs[0].ros_msg.header.frame_id == "pelvis_imu"
    shin = list(read_ros2_messages(tmp_path / "t.mcap", topics=[imu_topic("left_shin")]))
    assert shin[0].ros_msg.orientation_covariance[8] == pytest.approx(0.05 ** 2, rel=1e-6)

    # head and markers
    head_msgs = list(read_ros2_messages(tmp_path / "t.mcap", topics=["/head/pose"]))
    assert len(head_msgs) == 7
    p = head_msgs[2].ros_msg.pose     # the third valid sample is index 3
    np.testing.assert_allclose([p.orientation.w, p.orientation.x, p.orientation.y,
                                p.orientation.z, p.position.x, p.position.y, p.position.z],
                               head_T[3])
    mk = list(read_ros2_messages(tmp_path / "t.mcap", topics=["/markers"]))
    assert mk[0].ros_msg.data == "walk" and mk[0].log_time_ns == T0 + 100 * MS

    # our reader gives the same arrays back
    r = read_mcap_export(tmp_path / "t.mcap")
    np.testing.assert_array_equal(r["body_t_ns"], m.t_ns[valid_idx])
    np.testing.assert_array_equal(r["T_world_root"], m.T_world_root[valid_idx])
    np.testing.assert_array_equal(r["body_quats"], m.body_quats[valid_idx])
    np.testing.assert_array_equal(r["offsets_m"], m.offsets_m)
    np.testing.assert_allclose(r["contacts"], m.contacts[valid_idx])
    assert np.all(geodesic_distance(r["R_world_B_quats"], m.global_quats()[valid_idx]) < 1e-9)
    assert r["imu"]["pelvis"]["gyro_missing"].tolist() == [i == 3 for i in range(25)]
    assert r["markers"] == [(T0 + 100 * MS, "walk")]
    assert r["metadata"]["roshi"] == {"session_id": "abc"}


def test_read_mcap_export_errors(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(InputFileError, match="MCAP"):
        read_mcap_export(tmp_path / "x.mcap")
    with pytest.raises(InputFileError, match="no such file"):
        read_mcap_export(tmp_path / "none.mcap")


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mcap")
    profile = reference_profile()
    clock = {"t": 0}
    rec = SessionRecorder.create(root / "take", profile=profile, protocol="binary", port="sim",
                                 timestamps={"method": "device"}, clock=lambda: clock["t"],
                                 utc_clock=lambda: T0 - 50 * MS)
    rng = np.random.default_rng(0)
    for lo in range(0, 40, 10):
        for tid in profile.trackers:
            b = SampleBatch.empty(10)
            b.tracker_id[:] = tid
            b.seq[:] = np.arange(lo, lo + 10)
            b.t_utc_ns[:] = T0 + np.arange(lo, lo + 10) * 10 * MS + tid * 1000
            b.t_arrival_ns[:] = b.t_utc_ns + 2 * MS
            b.quat_wxyz[:] = quat_normalize(rng.normal(size=(10, 4)))
            b.gyro_rps[:] = rng.normal(size=(10, 3))
            rec.write_samples(b)
        clock["t"] += 100 * MS
        rec.tick()
    rec.marker("sit", T0 + 200 * MS)
    rec.close()
    session = root / "take"
    m = 10
    T = np.zeros((m, 7))
    T[:, 0] = 1.0
    T[:, 6] = 1.6 + 0.01 * np.arange(m)
    valid = np.ones(m, bool)
    valid[5] = False
    T[~valid] = np.nan
    head = HeadTrajectory(T0 + np.round(np.arange(m) * 1e9 / 30).astype(np.int64), T,
                          np.where(valid, 0.9, 0.0).astype(np.float32), valid, "tum", 30.0, 0.05)
    (session / "imports" / "tum").mkdir(parents=True)
    with pa.OSFile(str(session / "imports" / "tum" / "head_trajectory.arrow"), "wb") as f:
        table = head_to_table(head)
        with pa.ipc.new_file(f, table.schema) as w:
            w.write_table(table)
    return session


def test_session_export_without_and_with_pose_result(session, tmp_path):
    from roshi_engine.pose.result import PoseResult, save_pose_result
    out = export_session(session, "mcap", tmp_path / "raw.mcap")
    r = read_mcap_export(out)
    assert set(r["imu"]) == set(reference_profile().trackers.values())
    assert all(len(v["t_ns"]) == 40 for v in r["imu"].values())
    assert len(r["head_t_ns"]) == 9 and len(r["body_t_ns"]) == 0
    np.testing.assert_allclose(r["Ts_world_cpf"][:, 6], 1.6 + 0.01 * np.delete(np.arange(10), 5))
    assert r["markers"] == [(T0 + 200 * MS, "sit")]

    mo = _motion(T=9)
    mo = BodyMotion(t_ns=T0 + np.round(np.arange(9) * 1e9 / 30).astype(np.int64),
                    body_quats=mo.body_quats, T_world_root=mo.T_world_root,
                    joints_world=mo.joints_world, offsets_m=mo.offsets_m, contacts=mo.contacts)
    save_pose_result(session, PoseResult(
        t_ns=mo.t_ns, body_quats=mo.body_quats, T_world_root=mo.T_world_root,
        joints_world=mo.joints_world, contacts=mo.contacts, valid=np.ones(9, bool),
        skeleton=default_skeleton(1.7), method="roshi", provenance={"k": 1}))
    r = read_mcap_export(export_session(session, "mcap", tmp_path / "full.mcap"))
    np.testing.assert_array_equal(r["body_t_ns"], mo.t_ns)
    np.testing.assert_allclose(r["joints_world"], mo.joints_world, atol=1e-6)  # float32 store
    assert r["metadata"]["roshi"]["method"] == "roshi"
    assert r["schemas"]["/body/contacts"] == "std_msgs/msg/Float32MultiArray"
    with pytest.raises(InputFileError, match="no pose result"):
        export_session(session, "mcap", tmp_path / "x.mcap", method="egoallo")


def _ros2_encoder(schema: str):
    from mcap_ros2._dynamic import serialize_dynamic
    return serialize_dynamic(schema, MSGDEFS[schema])[schema]


def test_vectorised_cdr_is_byte_identical_to_mcap_ros2():
    from roshi_engine.export.formats.mcap_export import (contacts_layout, imu_layout,
                                                         pose_array_layout,
                                                         pose_stamped_layout, tf_layout)
    rng = np.random.default_rng(9)
    t = np.array([T0 + 123, 5 * 10**9 + 999_999_999])
    hdr = [{"stamp": {"sec": int(x) // 10**9, "nanosec": int(x) % 10**9}} for x in t]

    def xyz(v):
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}

    def q(v):
        return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2]), "w": float(v[3])}

    tf = rng.normal(size=(2, 22, 7))
    ours = tf_layout().encode(2, t_ns=t, tf=tf.reshape(2, -1))
    enc = _ros2_encoder("tf2_msgs/msg/TFMessage")
    for i in range(2):
        msg = {"transforms": [
            {"header": {**hdr[i], "frame_id": "world" if j == 0 else JOINT_NAMES[PARENTS[j]]},
             "child_frame_id": JOINT_NAMES[j],
             "transform": {"translation": xyz(tf[i, j, :3]), "rotation": q(tf[i, j, 3:])}}
            for j in range(22)]}
        assert ours[i] == enc(msg)
    poses = rng.normal(size=(2, 22, 7))
    ours = pose_array_layout().encode(2, t_ns=t, poses=poses.reshape(2, -1))
    enc = _ros2_encoder("geometry_msgs/msg/PoseArray")
    for i in range(2):
        assert ours[i] == enc({"header": {**hdr[i], "frame_id": "world"},
                               "poses": [{"position": xyz(p[:3]), "orientation": q(p[3:])}
                                         for p in poses[i]]})
    pose = rng.normal(size=(2, 7))
    ours = pose_stamped_layout().encode(2, t_ns=t, pose=pose)
    enc = _ros2_encoder("geometry_msgs/msg/PoseStamped")
    for i in range(2):
        assert ours[i] == enc({"header": {**hdr[i], "frame_id": "world"},
                               "pose": {"position": xyz(pose[i, :3]),
                                        "orientation": q(pose[i, 3:])}})
    data = rng.uniform(size=(2, 21)).astype(np.float32)
    ours = contacts_layout().encode(2, data=data)
    enc = _ros2_encoder("std_msgs/msg/Float32MultiArray")
    for i in range(2):
        assert ours[i] == enc({"layout": {"dim": [{"label": "joint", "size": 21, "stride": 21}],
                                          "data_offset": 0},
                               "data": [float(x) for x in data[i]]})
    cols = {k: rng.normal(size=(2, n)) for k, n in (("q", 4), ("q_cov", 9), ("gyro", 3),
                                                     ("gyro_cov", 9), ("acc", 3),
                                                     ("acc_cov", 9))}
    for frame in ("pelvis_imu", "left_upper_arm_imu"):   # string lengths change the padding
        ours = imu_layout(frame).encode(2, t_ns=t, **cols)
        enc = _ros2_encoder("sensor_msgs/msg/Imu")
        for i in range(2):
            assert ours[i] == enc({
                "header": {**hdr[i], "frame_id": frame}, "orientation": q(cols["q"][i]),
                "orientation_covariance": cols["q_cov"][i].tolist(),
                "angular_velocity": xyz(cols["gyro"][i]),
                "angular_velocity_covariance": cols["gyro_cov"][i].tolist(),
                "linear_acceleration": xyz(cols["acc"][i]),
                "linear_acceleration_covariance": cols["acc_cov"][i].tolist()})


def test_messages_in_log_time_order(tmp_path):
    m = _motion(T=6)
    imu = {"pelvis": ImuStream(T0 + np.array([50, 10, 30]) * MS, quat_normalize(np.ones((3, 4))),
                               np.zeros((3, 3)), np.zeros((3, 3)), np.full(3, np.nan))}
    write_mcap(tmp_path / "o.mcap", motion=m, imu=imu)
    with open(tmp_path / "o.mcap", "rb") as f:
        times = [msg.log_time for _, _, msg in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times) and len(times) == 6 * 3 + 3
