"""The session's egocentric video: where its frames are, which frame goes with which body frame,
and re-encoding the matched frames (optionally face-blurred) into one MP4.

A session carries egocentric frames as
- `imports/<kind>/video.mp4` with `rgb_frames.arrow` or `frames.arrow` (columns `frame_index`,
  `t_utc_ns`) giving each frame's UTC time (kinds "aria", "roshi_reference", "tum"), or
- an Aria import: `imports/aria/rgb_frames.arrow` (frame times of the VRS RGB stream "214-1")
  and the `.vrs` named in `imports/aria/provenance.json` (decoded with projectaria-tools).
Without a readable file the frame times alone still give references (frame indices + UTC).

`match_frames` picks, per body frame, the nearest video frame within `max_dt_ns`;
`encode_matched_frames` writes one output frame per body frame (MPEG-4 Part 2, "mp4v", the codec
OpenCV's bundled FFmpeg writes everywhere), so frame i of the MP4 is body frame i.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from roshi_engine.errors import InputFileError
from roshi_engine.export.formats.face_blur import FaceBlurConfig, anonymize_image

__all__ = ["VIDEO_IMPORTS", "EgocentricVideo", "find_egocentric_video", "match_frames",
           "iter_frames", "encode_matched_frames", "VideoStats"]

VIDEO_IMPORTS = ("aria", "roshi_reference", "tum")
ARIA_RGB_STREAM = "214-1"
ARIA_RGB_UPRIGHT = 3
"""Aria RGB frames as stored show the scene turned a quarter counter-clockwise."""
_FOURCC = "mp4v"


@dataclass(frozen=True, eq=False)
class EgocentricVideo:
    """Where a session's egocentric frames are."""

    frames_table: Path
    """The Arrow file with `frame_index` and `t_utc_ns` per frame."""
    frame_index: np.ndarray
    """(N,) int64 frame index into the video (VRS RGB stream index or MP4 frame number)."""
    t_utc_ns: np.ndarray
    """(N,) int64 UTC ns of each frame (-1 where unknown)."""
    source: Path | None
    """The readable video (`video.mp4` or the `.vrs`), or None (references only)."""
    kind: str
    """"mp4", "vrs" or "reference"."""
    stream: str = ""
    """VRS stream id of the RGB camera ("214-1"); "" for MP4."""
    upright_rot90: int = 0
    """`np.rot90` quarter turns that make a frame upright (Aria RGB frames are stored turned
    a quarter counter-clockwise: 3); used for face detection, frames are written as stored."""


def _read_frames_table(p: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        with pa.memory_map(str(p)) as src:
            table = pa.ipc.open_file(src).read_all()
    except pa.ArrowInvalid as e:
        raise InputFileError(f"is not an Arrow IPC file ({e})", path=p) from None
    for col in ("frame_index", "t_utc_ns"):
        if col not in table.column_names:
            raise InputFileError("missing column", path=p, field=col)
    return (np.asarray(table.column("frame_index").to_numpy(), np.int64),
            np.asarray(table.column("t_utc_ns").to_numpy(), np.int64))


def _vrs_sources(folder: Path) -> list[Path]:
    prov = folder / "provenance.json"
    if not prov.is_file():
        return []
    try:
        doc = json.loads(prov.read_text())
    except ValueError:
        return []
    out = []
    for rec in doc.get("sources", []):
        p = Path(str(rec.get("path", "")))
        if p.suffix.lower() == ".vrs" and p.is_file():
            out.append(p)
    return out


def _vrs_rgb_count(path: Path) -> int:
    from projectaria_tools.core import data_provider
    from projectaria_tools.core.stream_id import StreamId
    provider = data_provider.create_vrs_data_provider(str(path))
    if provider is None:
        return -1
    return int(provider.get_num_data(StreamId(ARIA_RGB_STREAM)))


def find_egocentric_video(session_dir: str | Path) -> EgocentricVideo | None:
    """The session's egocentric frames (module docstring), or None when it has none."""
    session_dir = Path(session_dir)
    for kind in VIDEO_IMPORTS:
        folder = session_dir / "imports" / kind
        table = next((folder / n for n in ("rgb_frames.arrow", "frames.arrow")
                      if (folder / n).is_file()), None)
        if table is None:
            continue
        idx, t = _read_frames_table(table)
        if (folder / "video.mp4").is_file():
            return EgocentricVideo(table, idx, t, folder / "video.mp4", "mp4")
        vrs = _vrs_sources(folder) if kind == "aria" else []
        if len(vrs) > 1:
            vrs = [p for p in vrs if _vrs_rgb_count(p) == len(idx)] or vrs[:1]
        if vrs:
            return EgocentricVideo(table, idx, t, vrs[0], "vrs", ARIA_RGB_STREAM,
                                   upright_rot90=ARIA_RGB_UPRIGHT)
        return EgocentricVideo(table, idx, t, None, "reference")
    return None


def match_frames(frame_t_ns: np.ndarray, t_ns: np.ndarray, max_dt_ns: int) -> np.ndarray:
    """(T,) int64: for each time in `t_ns` the position (into `frame_t_ns`) of the nearest frame
    within `max_dt_ns`, or -1. Frames with a negative time are never matched."""
    ft = np.asarray(frame_t_ns, np.int64)
    ok = np.flatnonzero(ft >= 0)
    out = np.full(np.shape(t_ns), -1, np.int64)
    if ok.size == 0:
        return out
    order = ok[np.argsort(ft[ok], kind="stable")]
    fs = ft[order]
    t = np.asarray(t_ns, np.int64)
    hi = np.clip(np.searchsorted(fs, t), 0, len(fs) - 1)
    lo = np.clip(hi - 1, 0, len(fs) - 1)
    pick = np.where(np.abs(fs[lo] - t) <= np.abs(fs[hi] - t), lo, hi)
    close = np.abs(fs[pick] - t) <= max_dt_ns
    out[close] = order[pick[close]]
    return out


def iter_frames(video: EgocentricVideo, wanted: np.ndarray) -> Iterator[tuple[int, np.ndarray]]:
    """(frame index, BGR uint8 image) for each distinct frame index in `wanted` (ascending)."""
    import cv2
    want = np.unique(np.asarray(wanted, np.int64)[np.asarray(wanted) >= 0])
    if video.source is None or want.size == 0:
        return
    if video.kind == "mp4":
        cap = cv2.VideoCapture(str(video.source))
        if not cap.isOpened():
            raise InputFileError("cannot be opened as a video", path=video.source)
        try:
            k, pos = 0, 0
            while k < want.size:
                ok, img = cap.read()
                if not ok:
                    return
                if pos == want[k]:
                    yield int(pos), img
                    k += 1
                pos += 1
        finally:
            cap.release()
    elif video.kind == "vrs":
        from projectaria_tools.core import data_provider
        from projectaria_tools.core.stream_id import StreamId
        provider = data_provider.create_vrs_data_provider(str(video.source))
        if provider is None:
            raise InputFileError("cannot be opened as a VRS file", path=video.source)
        sid = StreamId(video.stream)
        n = provider.get_num_data(sid)
        for i in want:
            if i >= n:
                return
            data, _ = provider.get_image_data_by_index(sid, int(i))
            rgb = np.asarray(data.to_numpy_array())
            yield int(i), (cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3
                           else cv2.cvtColor(rgb, cv2.COLOR_GRAY2BGR))


@dataclass(frozen=True)
class VideoStats:
    """What `encode_matched_frames` wrote."""

    frames: int
    """Frames in the MP4 (= body frames)."""
    decoded: int
    """Distinct source frames decoded."""
    missing: int
    """Output frames with no source frame (black)."""
    faces: int
    """Face boxes blurred (0 without blurring)."""
    height: int
    width: int
    channel_stats: dict[str, list[Any]]
    """Per channel (RGB order) min, max, mean, std of the output frames in [0, 1], each a
    list of 3 one-element lists (LeRobot's (3, 1, 1) image statistics)."""


def encode_matched_frames(video: EgocentricVideo, frame_pos: np.ndarray, out: str | Path,
                          fps: float, *, blur: FaceBlurConfig | None = None) -> VideoStats:
    """Write an MP4 at `out` with one frame per entry of `frame_pos` (positions into
    `video.frame_index`, -1: a black frame), at `fps`, faces blurred when `blur` is given."""
    import cv2
    pos = np.asarray(frame_pos, np.int64)
    src_index = np.where(pos >= 0, video.frame_index[np.clip(pos, 0, None)], -1)
    valid_src = src_index[src_index >= 0]
    if valid_src.size == 0 or video.source is None:
        raise InputFileError("no frame of the egocentric video matches the body frames",
                             path=video.source or video.frames_table)
    if np.any(np.diff(valid_src) < 0):  # frame order differs from time order: decode upfront
        cached = dict(iter_frames(video, valid_src))
        source: Iterator[tuple[int, np.ndarray]] = iter(sorted(cached.items()))
    else:
        source = iter_frames(video, valid_src)
    current: tuple[int, np.ndarray] | None = None
    decoded = 0
    faces = 0

    def frame_at(i: int) -> np.ndarray | None:
        """The (blurred) image of source frame i, decoding forward as needed."""
        nonlocal current, decoded, faces
        while current is None or current[0] < i:
            nxt = next(source, None)
            if nxt is None:
                return None
            img = nxt[1]
            if blur is not None:
                img, boxes = anonymize_image(img, blur, upright_rot90=video.upright_rot90)
                faces += int(len(boxes))
            current = (nxt[0], img)
            decoded += 1
        return current[1] if current[0] == i else None

    first = frame_at(int(valid_src[0]))
    if first is None:
        raise InputFileError("no frame of the egocentric video could be decoded",
                             path=video.source)
    h, w = first.shape[:2]
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*_FOURCC), float(fps), (w, h))
    if not writer.isOpened():
        raise InputFileError(f"cannot be written as an {_FOURCC} MP4", path=out)
    black = np.zeros((h, w, 3), np.uint8)
    s1 = np.zeros(3)
    s2 = np.zeros(3)
    lo = np.ones(3)
    hi = np.zeros(3)
    missing = 0
    try:
        for i in src_index:
            img = frame_at(int(i)) if i >= 0 else None
            if img is None:
                img = black
                missing += 1
            elif img.shape[:2] != (h, w):
                img = cv2.resize(img, (w, h))
            writer.write(img)
            mean_bgr, std_bgr = cv2.meanStdDev(img)
            m_rgb = mean_bgr[::-1, 0] / 255.0
            s_rgb = std_bgr[::-1, 0] / 255.0
            s1 += m_rgb
            s2 += s_rgb * s_rgb + m_rgb * m_rgb
            for c, ch in enumerate(cv2.split(img)[::-1]):
                vmin, vmax, _, _ = cv2.minMaxLoc(ch)
                lo[c] = min(lo[c], vmin / 255.0)
                hi[c] = max(hi[c], vmax / 255.0)
    finally:
        writer.release()
    n = max(1, len(src_index))
    mean = s1 / n
    std = np.sqrt(np.maximum(s2 / n - mean * mean, 0.0))

    def c(v: np.ndarray) -> list[Any]:
        return [[[float(x)]] for x in v]

    return VideoStats(frames=len(src_index), decoded=decoded, missing=missing, faces=faces,
                      height=h, width=w,
                      channel_stats={"min": c(lo), "max": c(hi), "mean": c(mean), "std": c(std)})
