"""Robot-episode export (LeRobot v2.1-style folder): layout and values read back with pyarrow
and `read_robot_episode`, retarget alignment, marker segments -> tasks, consent/subject, the
egocentric video (MP4 and Aria VRS sources) re-encoded one frame per row, and face blurring."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pytest

from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.errors import InputFileError
from roshi_engine.export import export_session
from roshi_engine.export.formats.egocentric_video import find_egocentric_video, match_frames
from roshi_engine.export.formats.face_blur import (FaceBlurConfig, anonymize_image,
                                                   anonymize_image_folder, blur_boxes,
                                                   boxes_from_rot90, detect_faces)
from roshi_engine.export.formats.motion import BodyMotion
from roshi_engine.export.formats.robot_episode import (DEFAULT_TASK, VIDEO_KEY,
                                                       RobotEpisodeConfig, RetargetMotion,
                                                       load_retarget, marker_segments,
                                                       read_robot_episode, write_robot_episode)
from roshi_engine.geometry.so3 import random_quat

T0 = 1_800_000_000_000_000_000
MS = 1_000_000
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"
try:  # a portrait photograph shipped with matplotlib: a real face for the detector
    import matplotlib
    GRACE = Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
except ImportError:  # pragma: no cover
    GRACE = Path("/nonexistent")


def _motion(T: int = 30, fps: float = 30.0, invalid: tuple[int, ...] = ()) -> BodyMotion:
    rng = np.random.default_rng(5)
    sk = default_skeleton(1.75)
    valid = np.ones(T, bool)
    valid[list(invalid)] = False
    root = np.concatenate([random_quat(rng, (T,)), rng.normal(size=(T, 3))], axis=1)
    return BodyMotion(t_ns=T0 + np.round(np.arange(T) * 1e9 / fps).astype(np.int64),
                      body_quats=random_quat(rng, (T, 21)), T_world_root=root,
                      joints_world=rng.normal(size=(T, 22, 3)), offsets_m=sk.offsets_m,
                      contacts=rng.uniform(size=(T, 21)).astype(np.float32), valid=valid,
                      method="roshi", provenance={"seed": 5})


def _retarget(t_ns: np.ndarray, n_joints: int = 29) -> RetargetMotion:
    N = len(t_ns)
    q = np.zeros((N, 7 + n_joints))
    q[:, 0] = np.arange(N) * 0.1
    q[:, 3] = 1.0
    q[:, 7:] = np.arange(N)[:, None] * 0.01 + np.arange(n_joints)[None] * 0.001
    names = ("base_x", "base_y", "base_z", "base_qw", "base_qx", "base_qy", "base_qz") + tuple(
        f"joint_{k}" for k in range(n_joints))
    return RetargetMotion("g1", names, q, np.asarray(t_ns, np.int64), "mem")


def _col(table: pa.Table, name: str) -> np.ndarray:
    c = table.column(name).to_pylist()
    return np.array(c)


def test_episode_layout_state_action_tasks(tmp_path):
    m = _motion(T=30, invalid=(3,))
    ret = _retarget(m.t_ns[::2])                     # retargeted at 15 Hz: interpolated
    markers = [{"t_utc_ns": int(m.t_ns[10]) - 5, "label": "pick up box"},
               {"t_utc_ns": int(m.t_ns[20]), "label": "walk"},
               {"t_utc_ns": int(m.t_ns[-1]) + 10 * 10**9, "label": "after the end"}]
    info = {"id": "sess-1", "subject": {"name": "A", "id": "s01", "height_m": 1.8},
            "notes": "lab", "consent": "manifest consent"}
    out = write_robot_episode(tmp_path / "ep", m, retarget=ret, markers=markers,
                              session_info=info, config=RobotEpisodeConfig(consent="signed v2"))
    for rel in ("meta/info.json", "meta/episodes.jsonl", "meta/tasks.jsonl",
                "meta/episodes_stats.jsonl", "meta/stats.json",
                "data/chunk-000/episode_000000.parquet", "roshi/episode.json",
                "roshi/segments.json"):
        assert (out / rel).is_file(), rel
    assert not (tmp_path / "ep.tmp").exists()
    ep = read_robot_episode(out)
    info_j, table = ep["info"], ep["table"]
    assert info_j["codebase_version"] == "v2.1" and info_j["fps"] == 30
    assert info_j["total_frames"] == 30 and info_j["robot_type"] == "g1"
    assert info_j["video_path"] is None and info_j["total_videos"] == 0
    assert info_j["features"]["observation.state"]["shape"] == [36]
    assert info_j["features"]["observation.state"]["names"][7] == "joint_0"
    np.testing.assert_array_equal(_col(table, "frame_index"), np.arange(30))
    np.testing.assert_array_equal(_col(table, "index"), np.arange(30))
    np.testing.assert_array_equal(_col(table, "episode_index"), 0)
    np.testing.assert_allclose(_col(table, "timestamp"), np.arange(30) / 30.0, atol=1e-6)
    np.testing.assert_array_equal(_col(table, "t_utc_ns"), m.t_ns)
    assert table.schema.field("timestamp").type == pa.float32()
    assert table.schema.field("observation.state").type == pa.list_(pa.float32())
    state = _col(table, "observation.state")
    # linear interpolation of the 15 Hz retarget onto 30 Hz; the last frame is past its end
    np.testing.assert_allclose(state[:29, 0], np.arange(29) * 0.05, atol=1e-6)
    np.testing.assert_allclose(state[:29, 7], np.arange(29) * 0.005, atol=1e-6)
    robot_valid = _col(table, "observation.robot.valid")
    assert robot_valid[:29].all() and not robot_valid[29]    # 33 ms past the last qpos
    action = _col(table, "action")
    np.testing.assert_array_equal(action[:-1], state[1:])
    np.testing.assert_array_equal(action[-1], state[-1])
    body_valid = _col(table, "observation.body.valid")
    assert not body_valid[3] and body_valid.sum() == 29
    np.testing.assert_allclose(_col(table, "observation.body.root_pose")[3],
                               m.T_world_root[2], rtol=1e-6)   # held frame
    np.testing.assert_allclose(_col(table, "observation.body.joints_world")[0],
                               m.joints_world[0].reshape(-1), rtol=1e-6)
    # markers -> tasks and segments
    assert [t["task"] for t in ep["tasks"]] == [DEFAULT_TASK, "pick up box", "walk"]
    ti = _col(table, "task_index")
    np.testing.assert_array_equal(ti[:10], 0)
    np.testing.assert_array_equal(ti[10:20], 1)
    np.testing.assert_array_equal(ti[20:], 2)
    assert ep["episodes"] == [{"episode_index": 0, "length": 30,
                               "tasks": [DEFAULT_TASK, "pick up box", "walk"]}]
    seg = ep["segments"]
    assert [(s["label"], s["frame_start"], s["frame_end"]) for s in seg] == [
        (DEFAULT_TASK, 0, 10), ("pick up box", 10, 20), ("walk", 20, 30)]
    assert seg[1]["t_start_ns"] == int(m.t_ns[10]) and seg[1]["from_marker"]
    # stats and provenance
    st = ep["stats"][0]["stats"]
    assert st["observation.state"]["count"] == [30] and len(st["observation.state"]["min"]) == 36
    assert st["timestamp"]["max"][0] == pytest.approx(29 / 30, rel=1e-6)
    doc = ep["episode"]
    assert doc["consent"] == "signed v2"                     # the flag beats the manifest
    assert doc["subject"]["id"] == "s01" and doc["notes"] == "lab"
    assert doc["session"]["id"] == "sess-1" and doc["state_source"] == "retarget:g1"
    assert doc["pose"]["provenance"] == {"seed": 5} and doc["frames"]["valid"] == 29


def test_episode_body_state_and_replacing(tmp_path):
    m = _motion(T=5)
    out = write_robot_episode(tmp_path / "ep", m, session_info={"consent": "ok"})
    ep = read_robot_episode(out)
    assert ep["info"]["features"]["observation.state"]["shape"] == [91]
    state = _col(ep["table"], "observation.state")
    np.testing.assert_allclose(state[:, :7], m.T_world_root, rtol=1e-6)
    np.testing.assert_allclose(state[:, 7:], m.body_quats.reshape(5, -1), rtol=1e-6)
    assert "observation.robot.valid" not in ep["table"].column_names
    assert ep["episode"]["consent"] == "ok" and ep["tasks"] == [{"task_index": 0,
                                                                 "task": DEFAULT_TASK}]
    write_robot_episode(out, _motion(T=4))                   # an earlier export is replaced
    assert read_robot_episode(out)["table"].num_rows == 4
    other = tmp_path / "mine"
    other.mkdir()
    (other / "precious.txt").write_text("x")
    with pytest.raises(InputFileError, match="not a roshi episode"):
        write_robot_episode(other, m)
    assert (other / "precious.txt").is_file()


def test_marker_segments_edges():
    t = np.arange(5) * 10
    ti, tasks, seg = marker_segments([{"t_utc_ns": -100, "label": "a"},
                                      {"t_utc_ns": 25, "label": ""}], t, "rest")
    assert tasks == ["a", "rest"] and ti.tolist() == [0, 0, 0, 1, 1]
    ti, tasks, seg = marker_segments([], t, "rest")
    assert tasks == ["rest"] and seg[0]["frame_end"] == 5


def test_load_retarget(tmp_path):
    assert load_retarget(tmp_path) is None
    d = tmp_path / "retarget" / "g1"
    d.mkdir(parents=True)
    names = np.array([f"j{k}" for k in range(29)])
    np.savez(d / "motion.npz", joint_names=names, qpos=np.zeros((4, 36)),
             t_ns=np.arange(4), fps=30.0)
    r = load_retarget(tmp_path)
    assert r.robot == "g1" and r.joint_names[:3] == ("base_x", "base_y", "base_z")
    assert len(r.joint_names) == 36 and load_retarget(tmp_path, "") is None
    with pytest.raises(InputFileError, match="h1"):
        load_retarget(tmp_path, "h1")
    np.savez(d / "motion.npz", joint_names=names[:5], qpos=np.zeros((4, 36)), t_ns=np.arange(4))
    with pytest.raises(InputFileError, match="joint_names"):
        load_retarget(tmp_path, "g1")


# -------------------------------------------------------------------------------------------
# egocentric frames and face blurring


def test_match_frames():
    ft = np.array([100, 133, -1, 166, 200])
    pos = match_frames(ft, np.array([90, 120, 140, 180, 500, 201]), 20)
    assert pos.tolist() == [0, 1, 1, 3, -1, 4]


def _write_table(path: Path, frame_index: np.ndarray, t_utc_ns: np.ndarray) -> None:
    table = pa.table({"frame_index": pa.array(frame_index, pa.int64()),
                      "t_utc_ns": pa.array(t_utc_ns, pa.int64())})
    with pa.OSFile(str(path), "wb") as f, pa.ipc.new_file(f, table.schema) as w:
        w.write_table(table)


def _bar(img: np.ndarray) -> int:
    """The frame number drawn as a white bar (-1 for a black frame)."""
    cols = img.mean(axis=(0, 2))
    return int(np.argmax(cols)) // 6 if cols.max() > 100 else -1


def test_episode_video_from_mp4_one_frame_per_row(tmp_path):
    folder = tmp_path / "imports" / "tum"
    folder.mkdir(parents=True)
    w = cv2.VideoWriter(str(folder / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25,
                        (128, 48))
    for k in range(20):               # frame k: a white bar at x = 6k .. 6k + 5
        img = np.zeros((48, 128, 3), np.uint8)
        img[:, 6 * k:6 * k + 6] = 255
        w.write(img)
    w.release()
    t_frames = T0 + 7 * MS + np.arange(20) * 40 * MS          # 25 Hz, offset 7 ms
    _write_table(folder / "frames.arrow", np.arange(20), t_frames)
    video = find_egocentric_video(tmp_path)
    assert video is not None and video.kind == "mp4"
    m = _motion(T=30, fps=30.0)                               # 1 s of body at 30 Hz
    out = write_robot_episode(tmp_path / "ep", m, video=video)
    ep = read_robot_episode(out)
    feat = ep["info"]["features"][VIDEO_KEY]
    assert feat["dtype"] == "video" and feat["shape"] == [48, 128, 3]
    assert ep["video"] is not None and ep["info"]["total_videos"] == 1
    ref = _col(ep["table"], f"{VIDEO_KEY}.frame_index")
    expected = match_frames(t_frames, m.t_ns, 50 * MS)
    np.testing.assert_array_equal(ref, expected)
    assert (expected[:25] >= 0).all() and (expected[25:] == -1).all()  # video ends at 0.77 s
    np.testing.assert_array_equal(_col(ep["table"], f"{VIDEO_KEY}.t_utc_ns"),
                                  np.where(expected >= 0, t_frames[expected], -1))
    cap = cv2.VideoCapture(str(ep["video"]))
    levels = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        levels.append(_bar(img))
    assert len(levels) == 30                                 # one video frame per row
    np.testing.assert_array_equal(levels, expected)           # frame i = matched frame; black
    assert ep["episode"]["video"]["encoded"]["missing"] == 5
    st = ep["stats"][0]["stats"][VIDEO_KEY]
    assert np.array(st["mean"]).shape == (3, 1, 1) and st["count"] == [30]
    # the same with face blurring switched on (nothing to find in bars: frames unchanged)
    blurred = read_robot_episode(write_robot_episode(
        tmp_path / "ep_blur", m, video=video,
        config=RobotEpisodeConfig(blur_faces=True, face_blur=FaceBlurConfig(min_size_px=40))))
    enc = blurred["episode"]["video"]["encoded"]
    assert enc["faces_blurred"] == 0
    assert blurred["episode"]["video"]["face_blur"]["min_size_px"] == 40
    # references only
    ref_only = write_robot_episode(tmp_path / "ep2", m, video=video,
                                   config=RobotEpisodeConfig(video="reference"))
    ep2 = read_robot_episode(ref_only)
    assert ep2["video"] is None and f"{VIDEO_KEY}.frame_index" in ep2["table"].column_names
    assert ep2["episode"]["video"]["kind"] == "mp4"


@pytest.mark.skipif(not (SHARED / "aria" / "vrs").is_dir(), reason="no shared Aria VRS sample")
def test_episode_video_from_aria_vrs(tmp_path):
    vrs = SHARED / "aria" / "vrs" / "aria_everyday_activities_recording.vrs"
    folder = tmp_path / "imports" / "aria"
    folder.mkdir(parents=True)
    _write_table(folder / "rgb_frames.arrow", np.arange(8), T0 + np.arange(8) * 100 * MS)
    (folder / "provenance.json").write_text(json.dumps({"sources": [{"path": str(vrs)}]}))
    video = find_egocentric_video(tmp_path)
    assert video.kind == "vrs" and video.source == vrs and video.stream == "214-1"
    assert video.upright_rot90 == 3
    m = _motion(T=8, fps=10.0)
    ep = read_robot_episode(write_robot_episode(tmp_path / "ep", m, video=video))
    assert ep["info"]["features"][VIDEO_KEY]["shape"] == [1408, 1408, 3]
    doc = ep["episode"]["video"]
    assert doc["encoded"]["decoded"] == 8 and doc["encoded"]["missing"] == 0
    assert doc["face_blur"] is None and doc["encoded"]["faces_blurred"] is None
    cap = cv2.VideoCapture(str(ep["video"]))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 8


def test_no_video_reference_kind(tmp_path):
    folder = tmp_path / "imports" / "aria"
    folder.mkdir(parents=True)
    _write_table(folder / "rgb_frames.arrow", np.arange(3), T0 + np.arange(3) * 33 * MS)
    video = find_egocentric_video(tmp_path)
    assert video.kind == "reference" and video.source is None
    ep = read_robot_episode(write_robot_episode(
        tmp_path / "ep", _motion(T=3), video=video, config=RobotEpisodeConfig(blur_faces=True)))
    assert ep["video"] is None and "nothing was blurred" in ep["episode"]["video"][
        "face_blur_note"]
    assert find_egocentric_video(tmp_path / "nothing") is None


def test_blur_boxes_blurs_only_the_boxes():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, size=(120, 160, 3), dtype=np.uint8)
    cfg = FaceBlurConfig(margin=0.0)
    out = blur_boxes(img, np.array([[40, 30, 50, 40]]), cfg)
    inside = (slice(30, 70), slice(40, 90))
    assert out[inside].std() < 0.3 * img[inside].std()
    mask = np.ones(img.shape[:2], bool)
    mask[inside] = False
    np.testing.assert_array_equal(out[mask], img[mask])
    grown = blur_boxes(img, np.array([[40, 30, 50, 40]]), FaceBlurConfig(margin=0.2))
    assert not np.array_equal(grown[25:30, 40:90], img[25:30, 40:90])   # margin blurred too
    np.testing.assert_array_equal(blur_boxes(img, np.zeros((0, 4))), img)


def test_boxes_from_rot90_maps_pixels_back():
    rng = np.random.default_rng(4)
    img = rng.integers(0, 256, size=(30, 50), dtype=np.uint8)
    for k in (0, 1, 2, 3):
        rot = np.rot90(img, k)
        box = np.array([[3, 5, 7, 4]])
        x, y, w, h = boxes_from_rot90(box, k, img.shape)[0]
        assert (w, h) == ((7, 4) if k % 2 == 0 else (4, 7))
        np.testing.assert_array_equal(np.rot90(img[y:y + h, x:x + w], k), rot[5:9, 3:10])


def test_face_detector_runs_and_blur_removes_the_face(tmp_path):
    noise = np.random.default_rng(1).integers(0, 256, size=(96, 128, 3), dtype=np.uint8)
    assert detect_faces(noise).shape[1] == 4                 # all three cascades run
    assert detect_faces(np.zeros((50, 50), np.uint8)).shape == (0, 4)
    if not GRACE.is_file():
        pytest.skip("matplotlib's grace_hopper.jpg sample is not installed")
    img = cv2.imread(str(GRACE))                             # a portrait photograph
    fast = FaceBlurConfig(min_size_px=80, profiles=False)    # keeps the test quick
    faces = detect_faces(img, fast)
    assert len(faces) == 1
    x, y, w, h = faces[0]
    assert 200 < x + w / 2 < 330 and 150 < y + h / 2 < 280 and w > 150   # her face
    small = detect_faces(img, FaceBlurConfig(min_size_px=40, profiles=False, max_side_px=300))
    assert len(small) == 1 and np.abs(small[0] - faces[0]).max() < 15   # boxes scaled back
    blurred, boxes = anonymize_image(img, fast)
    assert len(boxes) == 1 and len(detect_faces(blurred, fast)) == 0
    # stored sideways (as Aria RGB frames are): found when turned upright, boxes mapped back
    side = np.ascontiguousarray(np.rot90(img, -1))
    assert len(detect_faces(side, fast)) == 0
    blurred_side, side_boxes = anonymize_image(side, fast, upright_rot90=1)
    assert len(side_boxes) == 1
    x, y, w, h = side_boxes[0]
    np.testing.assert_array_equal(np.rot90(side[y:y + h, x:x + w], 1),
                                  img[faces[0][1]:faces[0][1] + faces[0][3],
                                      faces[0][0]:faces[0][0] + faces[0][2]])
    assert not np.array_equal(blurred_side[y:y + h, x:x + w], side[y:y + h, x:x + w])
    (tmp_path / "in").mkdir()
    cv2.imwrite(str(tmp_path / "in" / "a.jpg"), img)
    (tmp_path / "in" / "notes.txt").write_text("skip me")
    counts = anonymize_image_folder(tmp_path / "in", tmp_path / "out", fast)
    assert counts == {"a.jpg": 1} and (tmp_path / "out" / "a.jpg").is_file()


# -------------------------------------------------------------------------------------------
# from a session, through the format table


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    from roshi_engine.link.profile import reference_profile
    from roshi_engine.pose.result import PoseResult, save_pose_result
    from roshi_engine.session.manifest import read_manifest, write_manifest
    from roshi_engine.session.recorder import SessionRecorder
    root = tmp_path_factory.mktemp("episode")
    rec = SessionRecorder.create(root / "take", profile=reference_profile(), protocol="binary",
                                 port="sim", timestamps={"method": "device"},
                                 subject={"name": "Ada", "id": "s7", "height_m": 1.7},
                                 notes="kitchen", utc_clock=lambda: T0 - 1000)
    rec.marker("open fridge", T0 + 300 * MS)
    rec.close()
    s = root / "take"
    man = read_manifest(s)
    man["extra"]["consent"] = "research use, faces blurred"
    write_manifest(s, man)
    m = _motion(T=20)
    save_pose_result(s, PoseResult(t_ns=m.t_ns, body_quats=m.body_quats,
                                   T_world_root=m.T_world_root, joints_world=m.joints_world,
                                   contacts=m.contacts, valid=m.valid,
                                   skeleton=default_skeleton(1.7), method="roshi",
                                   provenance={}))
    (s / "retarget" / "g1").mkdir(parents=True)
    r = _retarget(m.t_ns)
    np.savez(s / "retarget" / "g1" / "motion.npz", joint_names=np.array(r.joint_names[7:]),
             qpos=r.qpos, t_ns=r.t_ns, fps=30.0)
    return s


def test_session_episode_export(session, tmp_path):
    out = export_session(session, "robot-episode", tmp_path / "episode", task="cooking")
    ep = read_robot_episode(out)
    assert ep["info"]["robot_type"] == "g1" and ep["table"].num_rows == 20
    assert [t["task"] for t in ep["tasks"]] == ["cooking", "open fridge"]
    ti = _col(ep["table"], "task_index")
    assert ti.tolist() == [0] * 9 + [1] * 11                 # marker at 300 ms = frame 9
    doc = ep["episode"]
    assert doc["consent"] == "research use, faces blurred"
    assert doc["subject"] == {"name": "Ada", "id": "s7", "height_m": 1.7}
    assert doc["notes"] == "kitchen" and doc["robot"]["name"] == "g1"
    np.testing.assert_allclose(_col(ep["table"], "observation.state")[:, 7:],
                               _retarget(np.arange(20)).qpos[:, 7:], atol=1e-6)
    flagged = read_robot_episode(export_session(session, "robot-episode", tmp_path / "e2",
                                                consent="withdrawn", robot=""))
    assert flagged["episode"]["consent"] == "withdrawn"
    assert flagged["episode"]["state_source"] == "body"
    default = export_session(session, "robot-episode")
    assert default == session / "exports" / "roshi.episode" and default.is_dir()
    with pytest.raises(InputFileError, match="--video"):
        export_session(session, "robot-episode", tmp_path / "e3", video="mp4")
