"""A robot-learning episode folder (`roshi export S --format robot-episode --out FOLDER`).

The folder is a one-episode dataset in the LeRobot v2.1 layout (the layout LeRobot's
`LeRobotDataset(repo_id, root=FOLDER)`, the GR00T loaders and Rerun's LeRobot importer read),
plus roshi's own records under `roshi/`:

    FOLDER/
      meta/info.json               codebase_version "v2.1", fps, features (names, shapes, dtypes)
      meta/episodes.jsonl          {"episode_index": 0, "tasks": [...], "length": T}
      meta/tasks.jsonl             {"task_index": k, "task": "<label>"} per task used
      meta/episodes_stats.jsonl    per-feature min/max/mean/std/count of the episode
      meta/stats.json              the same statistics (LeRobot v2.0 readers)
      data/chunk-000/episode_000000.parquet   one row per frame (columns below)
      videos/chunk-000/observation.images.egocentric/episode_000000.mp4
                                   only when the session holds decodable egocentric frames: one
                                   video frame per row (nearest RGB frame, face-blurred on request)
      roshi/episode.json           session id, subject, notes, consent, pose provenance, robot,
                                   video source and face blurring, frame conventions
      roshi/segments.json          marker segments: label, task_index, t_start_ns, t_end_ns,
                                   frame_start, frame_end (end exclusive)

Parquet columns (one row per frame of the body motion on a regular `fps` grid, float32 lists):
`timestamp` (s from the first frame), `frame_index`, `episode_index`, `index`, `task_index`
(LeRobot's bookkeeping); `t_utc_ns` int64; `observation.state` / `action` (below);
`observation.body.root_pose` [7] (T_world_root: qw qx qy qz tx ty tz, SLAM world Z up, m),
`observation.body.joint_quats` [84] (wxyz local rotations of joints 1..21, SMPL convention),
`observation.body.joints_world` [66] (22 joints x xyz, m), `observation.body.contacts` [21],
`observation.body.valid` bool (False: the pose method did not solve the frame; its values hold
the previous solved frame); with a retarget result `observation.robot.valid` bool;
`observation.images.egocentric.frame_index` / `.t_utc_ns` int64: the nearest egocentric frame
(an index into the session's frame table: the Aria VRS RGB stream or video.mp4), -1 for none.

State and action: with a retarget result (`<session>/retarget/<robot>/motion.npz`, keys
`joint_names`, `qpos` (T, 7 + n), `t_ns`, `fps`) `observation.state` is the robot's qpos
interpolated to the frame times (floating base x y z qw qx qy qz, then the joints, MuJoCo order),
else the body vector (root pose 7 + joint quaternions 84). `action` is the next frame's state
(the last frame repeats its own): the usual target for behaviour cloning from demonstrations.
Markers become segment labels and LeRobot tasks: frames from a marker up to the next one get
that marker's label as their task; frames before the first marker get `task` (default
"human motion").

Why LeRobot v2.1 rather than v3.0 or a bespoke layout: one episode per parquet file and per MP4
keeps a session's export self-contained (episodes from several sessions are merged by
renumbering, without rewriting shared files as v3.0's multi-episode files require); v2.1 is
what the most tools read today (GR00T converts v3 datasets back to it), and LeRobot ships a
v2.1 -> v3.0 converter. The parquet/JSON files need nothing beyond pyarrow to read.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from roshi_engine.body.topology import JOINT_NAMES, NUM_JOINTS
from roshi_engine.errors import InputFileError
from roshi_engine.export.formats.egocentric_video import (EgocentricVideo, VideoStats,
                                                          encode_matched_frames,
                                                          find_egocentric_video, match_frames)
from roshi_engine.export.formats.face_blur import FaceBlurConfig
from roshi_engine.export.formats.motion import BodyMotion, filled_motion
from roshi_engine.geometry.so3 import quat_normalize, quat_slerp

__all__ = [
    "CODEBASE_VERSION", "VIDEO_KEY", "DEFAULT_TASK", "RobotEpisodeConfig", "RetargetMotion",
    "load_retarget", "marker_segments", "write_robot_episode", "read_robot_episode",
    "DATA_PATH", "VIDEO_PATH", "export_robot_episode",
]

CODEBASE_VERSION = "v2.1"
VIDEO_KEY = "observation.images.egocentric"
DEFAULT_TASK = "human motion"
DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
CHUNKS_SIZE = 1000
RETARGET_DIR = "retarget"
RETARGET_FILE = "motion.npz"
_BASE_NAMES = ("base_x", "base_y", "base_z", "base_qw", "base_qx", "base_qy", "base_qz")


@dataclass(frozen=True)
class RobotEpisodeConfig:
    """Choices of a robot-episode export."""

    task: str = DEFAULT_TASK
    """Task text of the frames before the first marker (and of all frames without markers)."""
    video: Literal["auto", "reference", "none"] = "auto"
    """"auto": encode the matched egocentric frames into the episode MP4 when the session has a
    decodable video (else references only); "reference": frame references only; "none": no
    egocentric columns at all."""
    blur_faces: bool = False
    """Blur faces (OpenCV Haar cascades) in the encoded frames."""
    face_blur: FaceBlurConfig = field(default_factory=FaceBlurConfig)
    max_video_dt_s: float = 0.05
    """A body frame gets the nearest egocentric frame only within this time (s)."""
    consent: str | None = None
    """Consent statement carried into roshi/episode.json; None: the manifest's `extra.consent`."""
    robot: str | None = None
    """Retarget result to use (`<session>/retarget/<robot>/`); None: the only one present (the
    newest when there are several); "" never uses one."""
    episode_index: int = 0


@dataclass(frozen=True, eq=False)
class RetargetMotion:
    """A retarget result: the robot's qpos per frame."""

    robot: str
    joint_names: tuple[str, ...]
    """Names of the qpos entries (7 floating-base names + the joints)."""
    qpos: np.ndarray
    """(N, 7 + n) float64: base x y z, base quaternion wxyz, joint angles (MuJoCo order)."""
    t_ns: np.ndarray
    """(N,) int64 UTC ns."""
    path: str


def load_retarget(session_dir: str | Path, robot: str | None = None) -> RetargetMotion | None:
    """The session's retarget result of `robot` (None: the only one, or the newest); None when
    the session has none (or `robot == ""`). A named robot without a result, or a malformed
    file, is an `InputFileError`."""
    if robot == "":
        return None
    root = Path(session_dir) / RETARGET_DIR
    if robot is not None:
        path = root / robot / RETARGET_FILE
        if not path.is_file():
            raise InputFileError(f"has no retarget result for robot {robot!r}",
                                 path=session_dir, hint=f"run roshi retarget {session_dir}")
    else:
        found = sorted((p for p in root.glob(f"*/{RETARGET_FILE}") if p.is_file()),
                       key=lambda p: p.stat().st_mtime_ns) if root.is_dir() else []
        if not found:
            return None
        path = found[-1]
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not a pickle-free npz ({e})", path=path) from None
    for key in ("joint_names", "qpos", "t_ns"):
        if key not in data:
            raise InputFileError("missing key", path=path, field=key)
    qpos = np.asarray(data["qpos"], np.float64)
    t = np.asarray(data["t_ns"], np.int64).reshape(-1)
    names = tuple(str(n) for n in np.asarray(data["joint_names"]).reshape(-1))
    if qpos.ndim != 2 or qpos.shape[0] != t.shape[0] or qpos.shape[1] < 7:
        raise InputFileError(f"has shape {qpos.shape}, expected ({t.shape[0]}, 7 + joints)",
                             path=path, field="qpos")
    if len(names) == qpos.shape[1] - 7:
        names = _BASE_NAMES + names
    if len(names) != qpos.shape[1]:
        raise InputFileError(f"has {len(names)} names for {qpos.shape[1]} qpos entries",
                             path=path, field="joint_names")
    return RetargetMotion(robot=path.parent.name, joint_names=names, qpos=qpos, t_ns=t,
                          path=str(path))


def _retarget_on(ret: RetargetMotion, t_ns: np.ndarray, step_ns: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(T, n) qpos at `t_ns` (base quaternion slerped, the rest linear; clamped at the ends) and
    (T,) bool: within the retarget's time span (half a frame of slack)."""
    t = ret.t_ns
    if t.shape[0] == 1:
        return np.repeat(ret.qpos, len(t_ns), axis=0), np.abs(t_ns - t[0]) <= step_ns / 2
    i1 = np.clip(np.searchsorted(t, t_ns, side="right"), 1, len(t) - 1)
    i0 = i1 - 1
    w = ((t_ns - t[i0]) / np.maximum(t[i1] - t[i0], 1)).clip(0.0, 1.0)[:, None]
    q = (1.0 - w) * ret.qpos[i0] + w * ret.qpos[i1]
    q[:, 3:7] = quat_normalize(quat_slerp(ret.qpos[i0, 3:7], ret.qpos[i1, 3:7], w[:, 0]))
    inside = (t_ns >= t[0] - step_ns / 2) & (t_ns <= t[-1] + step_ns / 2)
    return q, inside


def marker_segments(markers: list[dict[str, Any]], t_ns: np.ndarray, default_task: str
                    ) -> tuple[np.ndarray, list[str], list[dict[str, Any]]]:
    """Per-frame task index, the task texts (index order) and the segment records.

    A marker at time m with label L labels the frames with m <= t < (next marker); frames before
    the first marker get `default_task`. Markers outside the frames still bound segments."""
    ms = sorted(((int(e["t_utc_ns"]), str(e.get("label", "")) or default_task)
                 for e in markers), key=lambda x: x[0])
    starts = [(int(t_ns[0]) if len(t_ns) else 0, default_task)] + ms
    tasks: list[str] = []
    task_index = np.zeros(len(t_ns), np.int64)
    segments: list[dict[str, Any]] = []
    for k, (t0, label) in enumerate(starts):
        t1 = starts[k + 1][0] if k + 1 < len(starts) else None
        f0 = int(np.searchsorted(t_ns, t0, side="left"))
        f1 = int(np.searchsorted(t_ns, t1, side="left")) if t1 is not None else len(t_ns)
        if k == 0:
            f0 = 0
        if f1 <= f0:
            continue
        if label not in tasks:
            tasks.append(label)
        ti = tasks.index(label)
        task_index[f0:f1] = ti
        segments.append({"label": label, "task_index": ti, "t_start_ns": int(t_ns[f0]),
                         "t_end_ns": int(t1) if t1 is not None else int(t_ns[-1]) + 1,
                         "frame_start": f0, "frame_end": f1, "from_marker": k > 0})
    return task_index, tasks, segments


def _feature(dtype: str, shape: list[int], names: Any = None) -> dict[str, Any]:
    return {"dtype": dtype, "shape": shape, "names": names}


def _stats(a: np.ndarray) -> dict[str, Any]:
    x = np.asarray(a, np.float64)
    x = x.reshape(x.shape[0], -1) if x.ndim > 1 else x[:, None]
    return {"min": x.min(axis=0).tolist(), "max": x.max(axis=0).tolist(),
            "mean": x.mean(axis=0).tolist(), "std": x.std(axis=0).tolist(),
            "count": [int(x.shape[0])]}


def _list_column(a: np.ndarray) -> pa.Array:
    a = np.ascontiguousarray(a, np.float32)
    n = a.shape[1]
    offsets = pa.array(np.arange(a.shape[0] + 1, dtype=np.int32) * n)
    return pa.ListArray.from_arrays(offsets, pa.array(a.reshape(-1)))


def _write_json(path: Path, obj: Any) -> None:
    path.write_text(json.dumps(obj, indent=2, allow_nan=False, default=str) + "\n",
                    encoding="utf-8")


def _write_jsonl(path: Path, rows: list[dict[str, Any]]) -> None:
    path.write_text("".join(json.dumps(r, allow_nan=False) + "\n" for r in rows),
                    encoding="utf-8")


def _clean(x: Any) -> Any:
    """JSON-safe copy: NaN/inf -> None, numpy scalars/arrays -> Python."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, np.generic):
        return _clean(x.item())
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def write_robot_episode(out_dir: str | Path, motion: BodyMotion, *,
                        retarget: RetargetMotion | None = None,
                        video: EgocentricVideo | None = None,
                        markers: list[dict[str, Any]] | None = None,
                        session_info: dict[str, Any] | None = None,
                        config: RobotEpisodeConfig = RobotEpisodeConfig()) -> Path:
    """Write the episode folder (module docstring) at `out_dir` from arrays; returns it.

    `session_info`: facts carried into roshi/episode.json (session id, path, created_utc,
    started_utc_ns, subject, notes, consent). The folder is built beside `out_dir`
    (`<out_dir>.tmp`) and renamed into place, replacing an earlier episode export there (any
    other non-empty folder is an `InputFileError`)."""
    out_dir = Path(out_dir)
    _check_replaceable(out_dir)
    tmp = out_dir.with_name(out_dir.name + ".tmp")
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        _write_episode(tmp, motion, retarget=retarget, video=video, markers=markers,
                       session_info=session_info, config=config)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _write_episode(tmp: Path, motion: BodyMotion, *, retarget: RetargetMotion | None,
                   video: EgocentricVideo | None, markers: list[dict[str, Any]] | None,
                   session_info: dict[str, Any] | None, config: RobotEpisodeConfig) -> None:
    m = filled_motion(motion)
    T = len(m)
    fps = m.fps
    fps_json: float | int = int(fps) if float(fps).is_integer() else float(fps)
    step_ns = 1e9 / fps
    ep = int(config.episode_index)
    chunk = ep // CHUNKS_SIZE
    info_in = dict(session_info or {})
    consent = config.consent if config.consent is not None else info_in.get("consent")
    task_index, tasks, segments = marker_segments(list(markers or []), m.t_ns, config.task)

    body_state = np.concatenate([m.T_world_root, m.body_quats.reshape(T, -1)], axis=1)
    body_names = (["root_qw", "root_qx", "root_qy", "root_qz", "root_tx", "root_ty", "root_tz"]
                  + [f"{n}_q{a}" for n in JOINT_NAMES[1:] for a in "wxyz"])
    robot_valid = None
    if retarget is not None:
        state, robot_valid = _retarget_on(retarget, m.t_ns, step_ns)
        state_names = list(retarget.joint_names)
        state_source = f"retarget:{retarget.robot}"
    else:
        state, state_names, state_source = body_state, body_names, "body"
    action = np.concatenate([state[1:], state[-1:]], axis=0)

    contacts = (np.zeros((T, NUM_JOINTS - 1), np.float32) if m.contacts is None
                else np.nan_to_num(m.contacts, nan=0.0))
    cols: dict[str, Any] = {
        "observation.state": state, "action": action,
        "observation.body.root_pose": m.T_world_root,
        "observation.body.joint_quats": m.body_quats.reshape(T, -1),
        "observation.body.joints_world": m.joints_world.reshape(T, -1),
        "observation.body.contacts": contacts,
    }
    features: dict[str, Any] = {
        "observation.state": _feature("float32", [state.shape[1]], state_names),
        "action": _feature("float32", [state.shape[1]], state_names),
        "observation.body.root_pose": _feature("float32", [7], body_names[:7]),
        "observation.body.joint_quats": _feature("float32", [84], body_names[7:]),
        "observation.body.joints_world": _feature(
            "float32", [66], [f"{n}_{a}" for n in JOINT_NAMES for a in "xyz"]),
        "observation.body.contacts": _feature("float32", [21], list(JOINT_NAMES[1:])),
        "observation.body.valid": _feature("bool", [1]),
    }
    scalars: dict[str, np.ndarray] = {"observation.body.valid": m.valid.astype(bool)}
    if robot_valid is not None:
        scalars["observation.robot.valid"] = robot_valid.astype(bool)
        features["observation.robot.valid"] = _feature("bool", [1])

    # egocentric frames
    frame_pos = None
    video_doc: dict[str, Any] | None = None
    stats_video: VideoStats | None = None
    (tmp / "meta").mkdir(parents=True)
    (tmp / "roshi").mkdir()
    if video is not None and config.video != "none":
        frame_pos = match_frames(video.t_utc_ns, m.t_ns, int(config.max_video_dt_s * 1e9))
        ref_index = np.where(frame_pos >= 0, video.frame_index[np.clip(frame_pos, 0, None)], -1)
        ref_t = np.where(frame_pos >= 0, video.t_utc_ns[np.clip(frame_pos, 0, None)], -1)
        scalars[f"{VIDEO_KEY}.frame_index"] = ref_index.astype(np.int64)
        scalars[f"{VIDEO_KEY}.t_utc_ns"] = ref_t.astype(np.int64)
        features[f"{VIDEO_KEY}.frame_index"] = _feature("int64", [1])
        features[f"{VIDEO_KEY}.t_utc_ns"] = _feature("int64", [1])
        video_doc = {"kind": video.kind, "source": str(video.source) if video.source else None,
                     "stream": video.stream or None, "frames_table": str(video.frames_table),
                     "matched_frames": int(np.count_nonzero(frame_pos >= 0)),
                     "max_dt_s": config.max_video_dt_s, "encoded": None,
                     "face_blur": asdict(config.face_blur) if config.blur_faces else None}
        if (config.video == "auto" and video.source is not None
                and np.any(frame_pos >= 0)):
            rel = VIDEO_PATH.format(episode_chunk=chunk, video_key=VIDEO_KEY, episode_index=ep)
            stats_video = encode_matched_frames(
                video, frame_pos, tmp / rel, fps,
                blur=config.face_blur if config.blur_faces else None)
            features[VIDEO_KEY] = {
                "dtype": "video", "shape": [stats_video.height, stats_video.width, 3],
                "names": ["height", "width", "channels"],
                "info": {"video.fps": fps_json, "video.height": stats_video.height,
                         "video.width": stats_video.width, "video.codec": "mpeg4",
                         "video.pix_fmt": "yuv420p", "video.is_depth_map": False,
                         "video.channels": 3, "has_audio": False}}
            video_doc["encoded"] = {"path": rel, "frames": stats_video.frames,
                                    "decoded": stats_video.decoded,
                                    "missing": stats_video.missing,
                                    "faces_blurred": stats_video.faces if config.blur_faces
                                    else None}
        elif config.blur_faces:
            video_doc["face_blur_note"] = ("no decodable egocentric video in the session: "
                                           "nothing was blurred")

    timestamp = ((m.t_ns - m.t_ns[0]) / 1e9).astype(np.float32)
    book = {"timestamp": timestamp, "frame_index": np.arange(T, dtype=np.int64),
            "episode_index": np.full(T, ep, np.int64),
            "index": np.arange(T, dtype=np.int64), "task_index": task_index,
            "t_utc_ns": m.t_ns.astype(np.int64)}
    features.update({"timestamp": _feature("float32", [1]),
                     "frame_index": _feature("int64", [1]),
                     "episode_index": _feature("int64", [1]), "index": _feature("int64", [1]),
                     "task_index": _feature("int64", [1]), "t_utc_ns": _feature("int64", [1])})
    arrays: dict[str, pa.Array] = {k: _list_column(v) for k, v in cols.items()}
    arrays.update({k: pa.array(v) for k, v in scalars.items()})
    arrays.update({k: pa.array(v) for k, v in book.items()})
    data_rel = DATA_PATH.format(episode_chunk=chunk, episode_index=ep)
    (tmp / data_rel).parent.mkdir(parents=True)
    pq.write_table(pa.table(arrays), tmp / data_rel)

    # meta
    stats = {k: _stats(v) for k, v in {**cols, **scalars, **book}.items()}
    if stats_video is not None:
        stats[VIDEO_KEY] = {**stats_video.channel_stats, "count": [stats_video.frames]}
    info = {
        "codebase_version": CODEBASE_VERSION, "robot_type": retarget.robot if retarget else None,
        "total_episodes": 1, "total_frames": T, "total_tasks": len(tasks),
        "total_videos": 1 if stats_video is not None else 0, "total_chunks": 1,
        "chunks_size": CHUNKS_SIZE, "fps": fps_json, "splits": {"train": "0:1"},
        "data_path": DATA_PATH, "video_path": VIDEO_PATH if stats_video is not None else None,
        "features": features,
        "roshi": {"format": "roshi-robot-episode", "format_version": 1,
                  "state_source": state_source, "see": "roshi/episode.json"},
    }
    _write_json(tmp / "meta" / "info.json", _clean(info))
    _write_jsonl(tmp / "meta" / "episodes.jsonl",
                 [{"episode_index": ep, "tasks": tasks, "length": T}])
    _write_jsonl(tmp / "meta" / "tasks.jsonl",
                 [{"task_index": i, "task": t} for i, t in enumerate(tasks)])
    _write_jsonl(tmp / "meta" / "episodes_stats.jsonl",
                 [{"episode_index": ep, "stats": _clean(stats)}])
    _write_json(tmp / "meta" / "stats.json", _clean(stats))

    episode = {
        "format": "roshi-robot-episode", "format_version": 1,
        "session": {k: info_in.get(k) for k in ("id", "path", "created_utc", "started_utc_ns")},
        "subject": info_in.get("subject"), "notes": info_in.get("notes", ""),
        "consent": consent,
        "frames": {"count": T, "fps": fps_json, "t0_utc_ns": int(m.t_ns[0]),
                   "valid": int(np.count_nonzero(m.valid))},
        "pose": {"method": m.method, "skeleton_source": m.skeleton_source,
                 "betas": m.betas.tolist(), "offsets_m": m.offsets_m.tolist(),
                 "provenance": m.provenance},
        "state_source": state_source,
        "robot": None if retarget is None else {
            "name": retarget.robot, "joint_names": list(retarget.joint_names),
            "source": retarget.path,
            "frames_inside": int(np.count_nonzero(robot_valid))},
        "video": video_doc,
        "conventions": {
            "world": "roshi SLAM world: Z up, metres, gravity-aligned",
            "quaternions": "wxyz",
            "body": "SMPL 22-joint topology; local rotations: identity = T-pose",
            "action": "observation.state of the next frame (last frame: its own)",
            "timestamp": "seconds since the first frame (t_utc_ns is absolute UTC)"},
    }
    _write_json(tmp / "roshi" / "episode.json", _clean(episode))
    _write_json(tmp / "roshi" / "segments.json", segments)


def _check_replaceable(out_dir: Path) -> None:
    """An existing `out_dir` may be replaced only when it is empty or an earlier episode export
    (meta/info.json with the roshi marker); anything else is an `InputFileError`."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise InputFileError("exists and is not a folder; give a new folder for the episode",
                             path=out_dir)
    if not any(out_dir.iterdir()):
        return
    try:
        info = json.loads((out_dir / "meta" / "info.json").read_text(encoding="utf-8"))
        ours = info.get("roshi", {}).get("format") == "roshi-robot-episode"
    except (OSError, ValueError, AttributeError):
        ours = False
    if not ours:
        raise InputFileError("exists and is not a roshi episode export; give a new or empty "
                             "folder", path=out_dir)


def read_robot_episode(folder: str | Path) -> dict[str, Any]:
    """Read an episode folder back: {"info", "episodes", "tasks", "stats", "episode",
    "segments", "table" (pyarrow.Table of the episode's parquet), "video" (Path or None)}.
    Checks that every feature of info.json is a parquet column (videos excepted) and that the
    row count matches; raises `InputFileError` naming the file and field otherwise."""
    folder = Path(folder)
    info_p = folder / "meta" / "info.json"
    try:
        info = json.loads(info_p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputFileError("missing: not an episode folder", path=info_p) from None

    def jsonl(name: str) -> list[dict[str, Any]]:
        p = folder / "meta" / name
        return [json.loads(line) for line in p.read_text(encoding="utf-8").splitlines() if line]

    episodes = jsonl("episodes.jsonl")
    ep = int(episodes[0]["episode_index"])
    chunk = ep // int(info.get("chunks_size", CHUNKS_SIZE))
    data_p = folder / info["data_path"].format(episode_chunk=chunk, episode_index=ep)
    try:
        table = pq.read_table(data_p)
    except FileNotFoundError:
        raise InputFileError("missing episode data", path=data_p) from None
    video = None
    for key, feat in info["features"].items():
        if feat["dtype"] == "video":
            video = folder / info["video_path"].format(episode_chunk=chunk, video_key=key,
                                                       episode_index=ep)
            if not video.is_file():
                raise InputFileError("missing video", path=video, field=key)
        elif key not in table.column_names:
            raise InputFileError("feature has no column", path=data_p, field=key)
    if table.num_rows != int(episodes[0]["length"]):
        raise InputFileError(f"has {table.num_rows} rows, episodes.jsonl says "
                             f"{episodes[0]['length']}", path=data_p, field="length")
    return {"info": info, "episodes": episodes, "tasks": jsonl("tasks.jsonl"),
            "stats": jsonl("episodes_stats.jsonl"),
            "episode": json.loads((folder / "roshi" / "episode.json").read_text()),
            "segments": json.loads((folder / "roshi" / "segments.json").read_text()),
            "table": table, "video": video}


def export_robot_episode(session_dir: str | Path, out: str | Path, *,
                         fps: float | None = 30.0, method: str | None = None,
                         robot: str | None = None, task: str | None = None,
                         video: str | None = None, blur_faces: bool | None = None,
                         consent: str | None = None, **options: Any) -> Path:
    """`roshi export SESSION --format robot-episode --out FOLDER`: the episode folder of the
    session's pose result, its retarget result (`robot`; default the only/newest one), its
    egocentric frames (`video`: "auto" | "reference" | "none"), markers and manifest facts.
    `consent` overrides the manifest's `extra.consent`."""
    from roshi_engine.export.formats.session_io import (reject_options, session_facts,
                                                        session_markers, session_motion)
    reject_options(options, "robot-episode")
    if video not in (None, "auto", "reference", "none"):
        raise InputFileError(f"is {video!r}; use auto, reference or none", field="--video")
    cfg = RobotEpisodeConfig(task=task or DEFAULT_TASK, video=video or "auto",
                             blur_faces=bool(blur_faces), consent=consent, robot=robot)
    motion = session_motion(session_dir, method=method, fps=fps)
    ego = find_egocentric_video(session_dir) if cfg.video != "none" else None
    return write_robot_episode(out, motion, retarget=load_retarget(session_dir, robot),
                               video=ego, markers=session_markers(session_dir),
                               session_info=session_facts(session_dir), config=cfg)
