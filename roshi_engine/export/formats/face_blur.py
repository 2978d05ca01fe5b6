"""Face anonymisation of egocentric frames: detect faces (OpenCV Haar cascades) and blur them.

`detect_faces(image)` returns (N, 4) int boxes `[x, y, w, h]` (pixels, top-left origin) from
OpenCV's shipped Haar cascades: the frontal-face cascade plus the profile cascade on the image
and on its mirror (profiles facing either way), merged by overlap, run on a copy shrunk to at
most `max_side_px` (640) on its longer side. `blur_boxes(image, boxes)`
replaces each box, grown by `margin` on every side, by a strong Gaussian blur (kernel ~ half the
box size) followed by pixelation, so a face is unrecognisable while the scene stays readable.
`anonymize_image` does both; `anonymize_image_folder` runs it over a folder of images.

Haar cascades find upright faces only: frames stored sideways (Aria's RGB camera) are turned
upright for detection (`upright_rot90`) and the boxes mapped back.

Limits: Haar cascades miss small (< `min_size_px`), strongly turned, occluded or badly lit faces;
a missed face stays visible. Check the output before sharing it. Images are H x W x 3 uint8 BGR
(OpenCV order) or H x W grey.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from roshi_engine.errors import InputFileError

__all__ = ["FaceBlurConfig", "detect_faces", "blur_boxes", "boxes_from_rot90", "anonymize_image",
           "anonymize_image_folder", "IMAGE_SUFFIXES"]

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class FaceBlurConfig:
    """How faces are found and blurred."""

    scale_factor: float = 1.1
    """Haar image-pyramid step (smaller finds more faces, slower)."""
    min_neighbors: int = 4
    """Detections a face needs among neighbouring windows (lower finds more, with false hits)."""
    min_size_px: int = 24
    """Smallest face side searched (pixels of the detection image, see `max_side_px`)."""
    max_side_px: int = 640
    """Detection runs on a copy shrunk so its longer side is at most this (0: full size);
    boxes are scaled back. Haar cascades cost grows with the pixel count."""
    profiles: bool = True
    """Also run the profile-face cascade (both directions)."""
    margin: float = 0.25
    """Each box is grown by this fraction of its size on every side before blurring."""
    pixel_block: int = 12
    """Pixelation: the blurred box is shrunk to about this many blocks across, then enlarged."""


_CASCADES: dict[str, object] = {}


def _cascade(name: str) -> object:
    import cv2
    if name not in _CASCADES:
        path = Path(cv2.data.haarcascades) / name
        c = cv2.CascadeClassifier(str(path))
        if c.empty():
            raise RuntimeError(f"OpenCV cascade {path} could not be loaded")
        _CASCADES[name] = c
    return _CASCADES[name]


def _grey(image: np.ndarray) -> np.ndarray:
    import cv2
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {img.dtype}")
    return cv2.equalizeHist(img)


def _merge(boxes: list[np.ndarray]) -> np.ndarray:
    """Drop boxes that overlap a larger kept box by more than half of the smaller one."""
    if not boxes:
        return np.zeros((0, 4), np.int64)
    b = np.concatenate(boxes).astype(np.int64).reshape(-1, 4)
    b = b[np.argsort(-(b[:, 2] * b[:, 3]), kind="stable")]
    kept: list[np.ndarray] = []
    for box in b:
        x0, y0, x1, y1 = box[0], box[1], box[0] + box[2], box[1] + box[3]
        dup = False
        for k in kept:
            ix = max(0, min(x1, k[0] + k[2]) - max(x0, k[0]))
            iy = max(0, min(y1, k[1] + k[3]) - max(y0, k[1]))
            if ix * iy > 0.5 * box[2] * box[3]:
                dup = True
                break
        if not dup:
            kept.append(box)
    return np.array(kept, np.int64).reshape(-1, 4)


def detect_faces(image: np.ndarray, config: FaceBlurConfig = FaceBlurConfig()) -> np.ndarray:
    """(N, 4) int64 face boxes [x, y, w, h] in `image` (BGR or grey uint8)."""
    import cv2
    g = _grey(image)
    scale = 1.0
    side = max(g.shape[:2])
    if config.max_side_px and side > config.max_side_px:
        scale = side / config.max_side_px
        g = cv2.resize(g, (max(1, round(g.shape[1] / scale)), max(1, round(g.shape[0] / scale))),
                       interpolation=cv2.INTER_AREA)
    kw = dict(scaleFactor=config.scale_factor, minNeighbors=config.min_neighbors,
              minSize=(config.min_size_px, config.min_size_px))
    found = [np.asarray(_cascade("haarcascade_frontalface_default.xml").detectMultiScale(g, **kw)
                        ).reshape(-1, 4)]
    if config.profiles:
        prof = _cascade("haarcascade_profileface.xml")
        found.append(np.asarray(prof.detectMultiScale(g, **kw)).reshape(-1, 4))
        flipped = np.asarray(prof.detectMultiScale(np.ascontiguousarray(g[:, ::-1]), **kw)
                             ).reshape(-1, 4)
        if flipped.size:
            flipped = flipped.copy()
            flipped[:, 0] = g.shape[1] - flipped[:, 0] - flipped[:, 2]
        found.append(flipped)
    boxes = _merge([f for f in found if f.size])
    if scale != 1.0 and boxes.size:
        boxes = np.round(boxes * scale).astype(np.int64)
    return boxes


def blur_boxes(image: np.ndarray, boxes: np.ndarray,
               config: FaceBlurConfig = FaceBlurConfig()) -> np.ndarray:
    """A copy of `image` with each box [x, y, w, h] (grown by `config.margin`) blurred and
    pixelated; pixels outside every grown box are unchanged."""
    import cv2
    out = np.array(image, copy=True)
    H, W = out.shape[:2]
    for x, y, w, h in np.asarray(boxes, np.int64).reshape(-1, 4):
        if w <= 0 or h <= 0:
            continue
        mx, my = int(round(w * config.margin)), int(round(h * config.margin))
        x0, y0 = max(0, x - mx), max(0, y - my)
        x1, y1 = min(W, x + w + mx), min(H, y + h + my)
        if x1 <= x0 or y1 <= y0:
            continue
        roi = out[y0:y1, x0:x1]
        k = max(3, (min(x1 - x0, y1 - y0) // 2) | 1)
        roi = cv2.GaussianBlur(roi, (k, k), 0)
        bw = max(1, min(config.pixel_block, x1 - x0))
        bh = max(1, min(config.pixel_block, y1 - y0))
        small = cv2.resize(roi, (bw, bh), interpolation=cv2.INTER_AREA)
        out[y0:y1, x0:x1] = cv2.resize(small, (x1 - x0, y1 - y0),
                                       interpolation=cv2.INTER_NEAREST)
    return out


def boxes_from_rot90(boxes: np.ndarray, k: int, shape: tuple[int, ...]) -> np.ndarray:
    """Boxes [x, y, w, h] found in `np.rot90(image, k)` mapped back to `image` (of `shape`)."""
    b = np.asarray(boxes, np.int64).reshape(-1, 4)
    k = k % 4
    if k == 0 or b.size == 0:
        return b
    H, W = shape[:2]
    x0, y0, x1, y1 = b[:, 0], b[:, 1], b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    if k == 1:      # counter-clockwise: rotated (x, y) <- original (W - y, x)
        xa, ya, xb, yb = W - y0, x0, W - y1, x1
    elif k == 2:
        xa, ya, xb, yb = W - x0, H - y0, W - x1, H - y1
    else:           # clockwise
        xa, ya, xb, yb = y0, H - x0, y1, H - x1
    lo_x, hi_x = np.minimum(xa, xb), np.maximum(xa, xb)
    lo_y, hi_y = np.minimum(ya, yb), np.maximum(ya, yb)
    return np.stack([lo_x, lo_y, hi_x - lo_x, hi_y - lo_y], axis=1)


def anonymize_image(image: np.ndarray, config: FaceBlurConfig = FaceBlurConfig(), *,
                    upright_rot90: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(blurred copy, the face boxes found) for one image. `upright_rot90`: quarter turns
    (`np.rot90`'s k, counter-clockwise) that make the image upright for the detector (Haar
    cascades find upright faces only); Aria RGB frames need 3 (one turn clockwise)."""
    k = int(upright_rot90) % 4
    view = np.ascontiguousarray(np.rot90(image, k)) if k else image
    boxes = boxes_from_rot90(detect_faces(view, config), k, np.shape(image))
    return blur_boxes(image, boxes, config), boxes


def anonymize_image_folder(in_dir: str | Path, out_dir: str | Path,
                           config: FaceBlurConfig = FaceBlurConfig()) -> dict[str, int]:
    """Blur faces in every image of `in_dir` (by suffix, `IMAGE_SUFFIXES`), written under the
    same names into `out_dir`. Returns {file name: faces found}."""
    import cv2
    in_dir, out_dir = Path(in_dir), Path(out_dir)
    if not in_dir.is_dir():
        raise InputFileError("is not a folder of images", path=in_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    for p in sorted(in_dir.iterdir()):
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise InputFileError("cannot be decoded as an image", path=p)
        blurred, boxes = anonymize_image(img, config)
        if not cv2.imwrite(str(out_dir / p.name), blurred):
            raise InputFileError("cannot be written", path=out_dir / p.name)
        counts[p.name] = int(len(boxes))
    return counts
