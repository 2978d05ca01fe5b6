"""MCAP export with ROS 2 messages (`roshi export S --format mcap --out FILE.mcap`).

An MCAP file (profile "ros2", schemas encoded "ros2msg", messages "cdr", zstd chunks) that ROS 2
bag tools (`ros2 bag info/play` with the rosbag2 MCAP storage plugin) and Foxglove read. Every
message's log time and header stamp is its UTC time. Topics:

- `/tf` (tf2_msgs/msg/TFMessage): per valid body frame, 22 transforms: `world` -> `pelvis`
  (T_world_root), then `<parent>` -> `<joint>` (translation = the skeleton's rest offset in the
  parent's frame, rotation = the SMPL local rotation);
- `/body/joints` (geometry_msgs/msg/PoseArray): per valid body frame, frame `world`, the 22 joints
  in SMPL order (position = `joints_world`, orientation = the bone rotation R_world_B);
- `/body/contacts` (std_msgs/msg/Float32MultiArray): contact probabilities of joints 1..21;
- `/head/pose` (geometry_msgs/msg/PoseStamped): T_world_cpf, frame `world`, valid samples only;
- `/trackers/<segment>/imu` (sensor_msgs/msg/Imu): every sample of that tracker, frame
  `<segment>_imu`: orientation R_Wi_S (sensor -> the tracker's own gravity-aligned world, not the
  SLAM world), angular velocity (rad/s) and acceleration (m/s^2) in the sensor frame; a missing
  vector is zero with covariance[0] = -1 (ROS "not provided"); orientation covariance zero
  (unknown) except index 8 (yaw variance) = heading accuracy^2 where reported;
- `/markers` (std_msgs/msg/String): marker labels at their times.

Quaternions in ROS messages are x, y, z, w fields (roshi's wxyz is converted here). Messages of
all topics are in log-time order. The file also holds an MCAP metadata record "roshi" (`format`,
`session_id`, `method`, `skeleton` JSON, `provenance` JSON). `read_mcap_export` reads a file back
into arrays (with mcap-ros2-support's decoder).

Encoding: the records are those `mcap_ros2.writer.Writer` writes (profile "ros2", one schema per
message type, one channel per topic); the CDR bytes come from `cdr.CdrLayout`, a vectorised
encoder for these fixed-layout messages, about 10x faster than encoding message dicts one by
one and byte-identical to mcap-ros2-support's encoder (tests/engine/test_export_mcap.py).
"""

from __future__ import annotations

import heapq
import json
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from roshi_engine.body.topology import JOINT_NAMES, NUM_JOINTS, PARENTS
from roshi_engine.errors import InputFileError
from roshi_engine.export.formats.cdr import CdrLayout
from roshi_engine.export.formats.motion import BodyMotion

__all__ = [
    "TOPIC_TF", "TOPIC_JOINTS", "TOPIC_CONTACTS", "TOPIC_HEAD", "TOPIC_MARKERS",
    "WORLD_FRAME", "MSGDEFS", "ImuStream", "HeadPoses", "imu_topic", "write_mcap",
    "tf_layout", "pose_array_layout", "pose_stamped_layout", "contacts_layout", "imu_layout",
    "read_mcap_export", "export_mcap",
]

TOPIC_TF = "/tf"
TOPIC_JOINTS = "/body/joints"
TOPIC_CONTACTS = "/body/contacts"
TOPIC_HEAD = "/head/pose"
TOPIC_MARKERS = "/markers"
WORLD_FRAME = "world"
_SEP = "=" * 80

# ROS 2 (Humble and later) message definitions, as rosbag2 stores them.
_DEFS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/String": "string data",
    "std_msgs/MultiArrayDimension": "string label\nuint32 size\nuint32 stride",
    "std_msgs/MultiArrayLayout": "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset",
    "std_msgs/Float32MultiArray": "std_msgs/MultiArrayLayout layout\nfloat32[] data",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "geometry_msgs/PoseArray": "std_msgs/Header header\ngeometry_msgs/Pose[] poses",
    "geometry_msgs/Transform": ("geometry_msgs/Vector3 translation\n"
                                "geometry_msgs/Quaternion rotation"),
    "geometry_msgs/TransformStamped": ("std_msgs/Header header\nstring child_frame_id\n"
                                       "geometry_msgs/Transform transform"),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
    "sensor_msgs/Imu": ("std_msgs/Header header\ngeometry_msgs/Quaternion orientation\n"
                        "float64[9] orientation_covariance\n"
                        "geometry_msgs/Vector3 angular_velocity\n"
                        "float64[9] angular_velocity_covariance\n"
                        "geometry_msgs/Vector3 linear_acceleration\n"
                        "float64[9] linear_acceleration_covariance"),
}


def _deps(name: str, seen: list[str]) -> list[str]:
    for line in _DEFS[name].splitlines():
        typ = line.split()[0].split("[")[0]
        if "/" in typ and typ not in seen:
            seen.append(typ)
            _deps(typ, seen)
    return seen


def _msgdef(name: str) -> str:
    """The concatenated ros2msg definition of `name` ("pkg/Type"): its text, then each
    dependency after a separator line and "MSG: pkg/Type"."""
    parts = [_DEFS[name]]
    for dep in _deps(name, []):
        parts.append(f"{_SEP}\nMSG: {dep}\n{_DEFS[dep]}")
    return "\n".join(parts) + "\n"


MSGDEFS: dict[str, str] = {
    f"{n.split('/')[0]}/msg/{n.split('/')[1]}": _msgdef(n)
    for n in ("tf2_msgs/TFMessage", "geometry_msgs/PoseArray", "geometry_msgs/PoseStamped",
              "sensor_msgs/Imu", "std_msgs/String", "std_msgs/Float32MultiArray")
}
"""Schema name ("pkg/msg/Type") -> concatenated ros2msg definition written to the file."""


@dataclass(frozen=True, eq=False)
class ImuStream:
    """One tracker's samples: (N,) int64 UTC ns, (N, 4) wxyz R_Wi_S, (N, 3) rad/s and m/s^2
    (NaN where absent), (N,) heading accuracy rad (NaN where absent)."""

    t_ns: np.ndarray
    quat_wxyz: np.ndarray
    gyro_rps: np.ndarray
    accel_mps2: np.ndarray
    accuracy_rad: np.ndarray


@dataclass(frozen=True, eq=False)
class HeadPoses:
    """Head trajectory: (M,) int64 UTC ns, (M, 7) T_world_cpf, (M,) bool valid."""

    t_ns: np.ndarray
    Ts_world_cpf: np.ndarray
    valid: np.ndarray


def imu_topic(segment: str) -> str:
    """The Imu topic of a tracker segment: `/trackers/<segment>/imu`."""
    return f"/trackers/{segment}/imu"


_BLOCK = 4096
"""Messages encoded per numpy call."""
Stream = Iterator[tuple[int, int, bytes]]
"""(log time ns, channel id, CDR bytes), in time order."""


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    q = np.asarray(q_wxyz, np.float64)
    return q[..., [1, 2, 3, 0]]


def _blocks(channel: int, t_ns: np.ndarray, encode: Callable[[slice], list[bytes]]) -> Stream:
    for start in range(0, len(t_ns), _BLOCK):
        sel = slice(start, min(start + _BLOCK, len(t_ns)))
        for t, data in zip(t_ns[sel].tolist(), encode(sel)):
            yield t, channel, data


def tf_layout() -> CdrLayout:
    """tf2_msgs/TFMessage with the 22 body transforms (`tf` columns: per transform
    tx ty tz qx qy qz qw)."""
    L = CdrLayout().uint32(NUM_JOINTS)
    for j in range(NUM_JOINTS):
        parent = WORLD_FRAME if j == 0 else JOINT_NAMES[PARENTS[j]]
        L.stamp().string(parent).string(JOINT_NAMES[j]).var("tf", "<f8", 7)
    return L


def pose_array_layout() -> CdrLayout:
    """geometry_msgs/PoseArray of the 22 joints (`poses`: per joint x y z qx qy qz qw)."""
    return CdrLayout().stamp().string(WORLD_FRAME).uint32(NUM_JOINTS).var("poses", "<f8",
                                                                          7 * NUM_JOINTS)


def pose_stamped_layout() -> CdrLayout:
    """geometry_msgs/PoseStamped (`pose`: x y z qx qy qz qw)."""
    return CdrLayout().stamp().string(WORLD_FRAME).var("pose", "<f8", 7)


def contacts_layout() -> CdrLayout:
    """std_msgs/Float32MultiArray of 21 contact probabilities (`data`)."""
    n = NUM_JOINTS - 1
    return (CdrLayout().uint32(1).string("joint").uint32(n).uint32(n).uint32(0).uint32(n)
            .var("data", "<f4", n))


def imu_layout(frame: str) -> CdrLayout:
    """sensor_msgs/Imu (`q` xyzw, `q_cov`, `gyro`, `gyro_cov`, `acc`, `acc_cov`)."""
    return (CdrLayout().stamp().string(frame).var("q", "<f8", 4).var("q_cov", "<f8", 9)
            .var("gyro", "<f8", 3).var("gyro_cov", "<f8", 9).var("acc", "<f8", 3)
            .var("acc_cov", "<f8", 9))


def _body_streams(ch: dict[str, int], m: BodyMotion) -> list[Stream]:
    idx = np.flatnonzero(m.valid)
    t = m.t_ns[idx]
    n = len(idx)
    tf = np.empty((n, NUM_JOINTS, 7))
    tf[:, 0, :3] = m.T_world_root[idx, 4:]
    tf[:, 0, 3:] = _xyzw(m.T_world_root[idx, :4])
    tf[:, 1:, :3] = m.offsets_m[1:]
    tf[:, 1:, 3:] = _xyzw(m.body_quats[idx])
    poses = np.concatenate([m.joints_world[idx], _xyzw(m.global_quats()[idx])], axis=-1)
    L_tf, L_pa = tf_layout(), pose_array_layout()
    streams = [
        _blocks(ch[TOPIC_TF], t, lambda s: L_tf.encode(len(t[s]), t_ns=t[s],
                                                       tf=tf[s].reshape(-1, 7 * NUM_JOINTS))),
        _blocks(ch[TOPIC_JOINTS], t, lambda s: L_pa.encode(len(t[s]), t_ns=t[s],
                                                           poses=poses[s].reshape(len(t[s]), -1))),
    ]
    if m.contacts is not None and TOPIC_CONTACTS in ch:
        c = m.contacts[idx].astype(np.float32)
        L_c = contacts_layout()
        streams.append(_blocks(ch[TOPIC_CONTACTS], t,
                               lambda s: L_c.encode(len(t[s]), data=c[s])))
    return streams


def _missing_cov(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vectors with NaN -> zero with covariance[0] = -1 (ROS: "not provided")."""
    bad = ~np.isfinite(v).all(axis=1)
    cov = np.zeros((len(v), 9))
    cov[bad, 0] = -1.0
    return np.where(bad[:, None], 0.0, v), cov


def _imu_stream(channel: int, segment: str, s: ImuStream) -> tuple[Stream, int]:
    t_all = np.asarray(s.t_ns, np.int64)
    order = np.argsort(t_all, kind="stable")
    order = order[t_all[order] >= 0]
    t = t_all[order]
    gyro, gyro_cov = _missing_cov(np.asarray(s.gyro_rps, np.float64)[order])
    acc, acc_cov = _missing_cov(np.asarray(s.accel_mps2, np.float64)[order])
    acc_rad = np.asarray(s.accuracy_rad, np.float64)[order]
    q_cov = np.zeros((len(t), 9))
    q_cov[:, 8] = np.where(np.isfinite(acc_rad), acc_rad * acc_rad, 0.0)
    q = _xyzw(np.asarray(s.quat_wxyz)[order])
    L = imu_layout(f"{segment}_imu")
    return _blocks(channel, t, lambda k: L.encode(len(t[k]), t_ns=t[k], q=q[k], q_cov=q_cov[k],
                                                  gyro=gyro[k], gyro_cov=gyro_cov[k],
                                                  acc=acc[k], acc_cov=acc_cov[k])), len(t)


def write_mcap(out: str | Path, *, motion: BodyMotion | None = None,
               imu: Mapping[str, ImuStream] | None = None, head: HeadPoses | None = None,
               markers: Sequence[Mapping[str, Any]] = (),
               metadata: Mapping[str, str] | None = None) -> dict[str, int]:
    """Write an MCAP file at `out` (atomically: `<out>.tmp`, then rename) with the topics of the
    module docstring for whatever is given. `markers`: events with `t_utc_ns` and `label`.
    Messages of all topics are merged into log-time order (ties: topic order of the table).

    Returns the number of messages per topic."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer

    import roshi_engine

    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    counts: dict[str, int] = {}
    try:
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="ros2", library=f"roshi {roshi_engine.__version__}")
            schema_ids = {name: w.register_schema(name, SchemaEncoding.ROS2, text.encode())
                          for name, text in MSGDEFS.items()}
            ch: dict[str, int] = {}

            def channel(topic: str, schema: str) -> int:
                ch[topic] = w.register_channel(topic, MessageEncoding.CDR, schema_ids[schema])
                return ch[topic]

            streams: list[Stream] = []
            if motion is not None:
                channel(TOPIC_TF, "tf2_msgs/msg/TFMessage")
                channel(TOPIC_JOINTS, "geometry_msgs/msg/PoseArray")
                n = int(np.count_nonzero(motion.valid))
                counts[TOPIC_TF] = counts[TOPIC_JOINTS] = n
                if motion.contacts is not None:
                    channel(TOPIC_CONTACTS, "std_msgs/msg/Float32MultiArray")
                    counts[TOPIC_CONTACTS] = n
                streams += _body_streams(ch, motion)
            if head is not None:
                ok = np.flatnonzero(head.valid & np.isfinite(head.Ts_world_cpf).all(axis=1)
                                    & (np.asarray(head.t_ns) >= 0))
                th = np.asarray(head.t_ns, np.int64)[ok]
                pose = np.concatenate([head.Ts_world_cpf[ok, 4:],
                                       _xyzw(head.Ts_world_cpf[ok, :4])], axis=-1)
                L_h = pose_stamped_layout()
                streams.append(_blocks(channel(TOPIC_HEAD, "geometry_msgs/msg/PoseStamped"), th,
                                       lambda s: L_h.encode(len(th[s]), t_ns=th[s],
                                                            pose=pose[s])))
                counts[TOPIC_HEAD] = len(th)
            for segment, stream in sorted((imu or {}).items()):
                topic = imu_topic(segment)
                st, n = _imu_stream(channel(topic, "sensor_msgs/msg/Imu"), segment, stream)
                streams.append(st)
                counts[topic] = n
            evs = sorted(markers, key=lambda e: int(e["t_utc_ns"]))
            if evs:
                cid = channel(TOPIC_MARKERS, "std_msgs/msg/String")
                streams.append(iter([(int(e["t_utc_ns"]), cid,
                                      CdrLayout().string(str(e.get("label", ""))).encode(1)[0])
                                     for e in evs]))
                counts[TOPIC_MARKERS] = len(evs)
            seq: dict[int, int] = {}
            for t, cid, data in heapq.merge(*streams, key=lambda x: x[0]):
                seq[cid] = seq.get(cid, -1) + 1
                w.add_message(cid, log_time=t, data=data, publish_time=t, sequence=seq[cid])
            w.add_metadata("roshi", {str(k): str(v) for k, v in (metadata or {}).items()})
            w.finish()
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return counts


def _wxyz(q: Any) -> list[float]:
    return [q.w, q.x, q.y, q.z]


def _xyz(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


def read_mcap_export(path: str | Path) -> dict[str, Any]:
    """Read a file written by `write_mcap` (with the mcap-ros2 decoder) into arrays:

    `body_t_ns` (T,), `T_world_root` (T, 7), `body_quats` (T, 21, 4), `offsets_m` (22, 3) (from
    /tf), `joints_world` (T, 22, 3) and `R_world_B_quats` (T, 22, 4) (from /body/joints),
    `contacts` (T, 21), `head_t_ns` / `Ts_world_cpf`, `imu` {segment: dict(t_ns, quat_wxyz,
    gyro_rps, accel_mps2)}, `markers` [(t_ns, label)], `metadata` {name: {key: value}},
    `schemas` {topic: schema name}. Raises `InputFileError` for a file that is not MCAP."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = Path(path)
    tf: list[tuple[int, Any]] = []
    joints: list[tuple[int, Any]] = []
    contacts: list[Any] = []
    head: list[tuple[int, Any]] = []
    imu: dict[str, list[tuple[int, Any]]] = {}
    markers: list[tuple[int, str]] = []
    schemas: dict[str, str] = {}
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            for schema, channel, message, msg in reader.iter_decoded_messages():
                schemas[channel.topic] = schema.name if schema is not None else ""
                t = int(message.log_time)
                if channel.topic == TOPIC_TF:
                    tf.append((t, msg))
                elif channel.topic == TOPIC_JOINTS:
                    joints.append((t, msg))
                elif channel.topic == TOPIC_CONTACTS:
                    contacts.append(list(msg.data))
                elif channel.topic == TOPIC_HEAD:
                    head.append((t, msg))
                elif channel.topic == TOPIC_MARKERS:
                    markers.append((t, msg.data))
                elif channel.topic.startswith("/trackers/") and channel.topic.endswith("/imu"):
                    imu.setdefault(channel.topic[len("/trackers/"):-len("/imu")], []).append(
                        (t, msg))
    except FileNotFoundError:
        raise InputFileError("missing (no such file)", path=path) from None
    except (McapError, ValueError, EOFError) as e:
        raise InputFileError(f"is not a readable MCAP file ({e})", path=path) from None

    out: dict[str, Any] = {"schemas": schemas, "metadata": metadata, "markers": markers}
    T = len(tf)
    out["body_t_ns"] = np.array([t for t, _ in tf], np.int64)
    root = np.zeros((T, 7))
    local = np.zeros((T, NUM_JOINTS - 1, 4))
    offsets = np.zeros((NUM_JOINTS, 3))
    for i, (_, msg) in enumerate(tf):
        for tr in msg.transforms:
            j = JOINT_NAMES.index(tr.child_frame_id)
            q = _wxyz(tr.transform.rotation)
            p = _xyz(tr.transform.translation)
            if j == 0:
                root[i] = q + p
            else:
                local[i, j - 1] = q
                offsets[j] = p
    out.update(T_world_root=root, body_quats=local, offsets_m=offsets)
    out["joints_world"] = np.array([[_xyz(p.position) for p in msg.poses] for _, msg in joints]
                                   ).reshape(-1, NUM_JOINTS, 3)
    out["R_world_B_quats"] = np.array([[_wxyz(p.orientation) for p in msg.poses]
                                       for _, msg in joints]).reshape(-1, NUM_JOINTS, 4)
    out["contacts"] = np.array(contacts, np.float32).reshape(-1, NUM_JOINTS - 1)
    out["head_t_ns"] = np.array([t for t, _ in head], np.int64)
    out["Ts_world_cpf"] = np.array([_wxyz(m.pose.orientation) + _xyz(m.pose.position)
                                    for _, m in head]).reshape(-1, 7)
    out["imu"] = {seg: {"t_ns": np.array([t for t, _ in rows], np.int64),
                        "quat_wxyz": np.array([_wxyz(m.orientation) for _, m in rows]),
                        "gyro_rps": np.array([_xyz(m.angular_velocity) for _, m in rows]),
                        "accel_mps2": np.array([_xyz(m.linear_acceleration) for _, m in rows]),
                        "gyro_missing": np.array([m.angular_velocity_covariance[0] == -1
                                                  for _, m in rows], bool)}
                  for seg, rows in imu.items()}
    return out


def export_mcap(session_dir: str | Path, out: str | Path, *, fps: float | None = 30.0,
                method: str | None = None, imu: bool | None = None,
                **options: Any) -> Path:
    """`roshi export SESSION --format mcap`: body (when the session has a pose result; a named
    `method` must exist), head trajectory, tracker samples (unless `imu` is False) and markers.
    """
    from roshi_engine.export.formats.session_io import (prepare_out, reject_options,
                                                        session_facts, session_head, session_imu,
                                                        session_markers, session_motion)
    reject_options(options, "mcap")
    from roshi_engine.pose.result import list_pose_results
    motion: BodyMotion | None = None
    if method is not None or list_pose_results(session_dir):
        motion = session_motion(session_dir, method=method, fps=fps)
    facts = session_facts(session_dir)
    meta = {"format": "roshi-mcap", "format_version": "1", "session_id": str(facts["id"]),
            "method": motion.method if motion is not None else "",
            "skeleton": json.dumps({"offsets_m": motion.offsets_m.tolist(),
                                    "betas": motion.betas.tolist(),
                                    "source": motion.skeleton_source}) if motion else "",
            "provenance": json.dumps(motion.provenance, default=str) if motion else ""}
    write_mcap(prepare_out(out), motion=motion,
               imu=session_imu(session_dir) if imu is not False else None,
               head=session_head(session_dir), markers=session_markers(session_dir),
               metadata=meta)
    return Path(out)
