"""Read an OptiTrack Motive CSV export of a skeleton: bone positions/rotations per frame, mapped to
the SMPL 22 joints in roshi's Z-up world, on a UTC timeline.

The layout (Motive 1.2x-3.x "Export Tracking Data" to CSV):
```
Format Version,1.23,Take Name,T1,...,Export Frame Rate,120.000000,Capture Start Time,
    2024-05-02 03.04.05.678 PM,...,Rotation Type,Quaternion,Length Units,Millimeters,
    Coordinate Space,Global
<blank line>
,Type,Bone,Bone,...,Bone Marker,...,Marker,...
,Name,Skeleton:Hip,Skeleton:Hip,...
,ID,1,1,...
,Parent,...                                  (Motive 2.2+; optional)
,,Rotation,Rotation,Rotation,Rotation,Position,Position,Position,...
Frame,Time (Seconds),X,Y,Z,W,X,Y,Z,...
0,0.000000,0.01,0.02,...
```
Only columns of Type "Bone" are read (markers and rigid bodies are skipped); a bone's name is
"<asset>:<bone>" (older exports: "<asset>_<bone>"). Empty cells (an occluded bone) read as NaN.
Rotations are read when "Rotation Type" is "Quaternion" (X, Y, Z, W columns: xyzw, converted to
wxyz); with Euler exports only positions are kept. "Coordinate Space" must be "Global".

Units: "Length Units" (Meters / Centimeters / Millimeters), else guessed from the size of the
skeleton (pelvis-head distance: <= 3 -> m, <= 300 -> cm, else mm). Axes: Motive's world is
right-handed and Y-up by default; `to_z_up` of `roshi_engine.evaluation.bvh` maps it to roshi's
Z-up world (+90° about x: y -> z, z -> -y). "auto" picks Y or Z as the axis along which the head
is above the feet.

Time: Motive writes "Capture Start Time" as the local wall-clock time of the capture PC, e.g.
"2024-05-02 03.04.05.678 PM" (also "... P.M." or a 24 h clock). It becomes UTC with `timezone`
("local": this machine's time zone, "UTC", "+02:00", or an IANA name such as "Europe/Zurich");
`start_utc` (ISO-8601) replaces it; `offset_s` is then added (a measured clock offset). Frame k is
at `start + Time (Seconds)[k] + offset`.

SMPL mapping (Motive's default skeletons: Hip, Ab, Chest, Neck, Head, LShoulder, LUArm, LFArm,
LHand, LThigh, LShin, LFoot, LToe, and R*): a Motive bone's position is its proximal joint, so
pelvis <- Hip, spine1 <- Ab, spine3 <- Chest, neck, head, left_collar <- LShoulder,
left_shoulder <- LUArm, left_elbow <- LFArm, left_wrist <- LHand, left_hip <- LThigh,
left_knee <- LShin, left_ankle <- LFoot, left_foot <- LToe (and right). spine2 is synthesized
half way between spine1 and spine3; a missing spine1/spine3 at 1/3 / 2/3 of pelvis -> neck, a
missing neck half way between spine3 and the head, collars half way between spine3 and the
shoulder, a missing toe or head copied from its parent. Names are matched after
`skeleton_map.normalize_joint_name` (case, separators, namespace), with "Left*/Right*" spellings
(LeftUpperArm, LeftForearm, LeftThigh, LeftShin, ...) accepted too.

`write_motive_csv` writes the same layout (used by the tests and to make sample files).
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone as dt_timezone
from pathlib import Path
from typing import Literal

import numpy as np

from roshi_engine.body import topology as smpl
from roshi_engine.errors import InputFileError
from roshi_engine.evaluation.bvh import to_z_up
from roshi_engine.evaluation.skeleton_map import normalize_joint_name
from roshi_engine.geometry.so3 import quat_normalize, quat_xyzw_to_wxyz

__all__ = [
    "MOTIVE_BONES",
    "MotiveTake",
    "parse_capture_start_time",
    "read_motive_csv",
    "write_motive_csv",
]

Units = Literal["auto", "m", "cm", "mm"]
UpAxis = Literal["auto", "y", "z"]

_UNIT_WORDS = {"meters": "m", "metres": "m", "meter": "m", "m": "m",
               "centimeters": "cm", "centimetres": "cm", "cm": "cm",
               "millimeters": "mm", "millimetres": "mm", "mm": "mm"}
_UNIT_SCALE = {"m": 1.0, "cm": 0.01, "mm": 0.001}

MOTIVE_BONES: tuple[str, ...] = (
    "Hip", "Ab", "Chest", "Neck", "Head",
    "LShoulder", "LUArm", "LFArm", "LHand", "RShoulder", "RUArm", "RFArm", "RHand",
    "LThigh", "LShin", "LFoot", "LToe", "RThigh", "RShin", "RFoot", "RToe",
)
"""The bones of Motive's default (Baseline / Conventional) skeletons, parents first."""

MOTIVE_PARENTS: dict[str, str] = {
    "Ab": "Hip", "Chest": "Ab", "Neck": "Chest", "Head": "Neck",
    "LShoulder": "Chest", "LUArm": "LShoulder", "LFArm": "LUArm", "LHand": "LFArm",
    "RShoulder": "Chest", "RUArm": "RShoulder", "RFArm": "RUArm", "RHand": "RFArm",
    "LThigh": "Hip", "LShin": "LThigh", "LFoot": "LShin", "LToe": "LFoot",
    "RThigh": "Hip", "RShin": "RThigh", "RFoot": "RShin", "RToe": "RFoot",
}
"""Parent bone of each default Motive bone (the Parent row of `write_motive_csv`)."""


def _sides(templates: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    return (tuple(t.format(s=s) for t in templates for s in ("l", "left")),
            tuple(t.format(s=s) for t in templates for s in ("r", "right")))


_LIMBS: dict[str, tuple[str, ...]] = {
    "collar": ("{s}shoulder", "{s}clavicle", "{s}collar"),
    "shoulder": ("{s}uarm", "{s}upperarm", "{s}uparm", "{s}arm"),
    "elbow": ("{s}farm", "{s}forearm", "{s}lowerarm"),
    "wrist": ("{s}hand", "{s}wrist"),
    "hip": ("{s}thigh", "{s}upperleg", "{s}upleg"),
    "knee": ("{s}shin", "{s}lowerleg", "{s}leg", "{s}calf"),
    "ankle": ("{s}foot", "{s}ankle"),
    "foot": ("{s}toe", "{s}toes", "{s}toebase"),
}
_TABLE: dict[str, tuple[str, ...]] = {
    "pelvis": ("hip", "hips", "pelvis"),
    "spine1": ("ab", "spine", "abdomen"),
    "spine3": ("chest", "spine2", "thorax"),
    "neck": ("neck",),
    "head": ("head",),
}
for _part, _templates in _LIMBS.items():
    _TABLE[f"left_{_part}"], _TABLE[f"right_{_part}"] = _sides(_templates)
_REQUIRED = ("pelvis", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
             "right_ankle", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
             "left_wrist", "right_wrist")


@dataclass(frozen=True)
class MotiveTake:
    """One skeleton of a Motive CSV export, in roshi's Z-up world (metres, UTC ns)."""

    t_utc_ns: np.ndarray
    """(T,) int64 UTC ns of each frame."""
    time_s: np.ndarray
    """(T,) float64 the file's "Time (Seconds)" column."""
    frame: np.ndarray
    """(T,) int64 the file's "Frame" column."""
    fps: float
    """"Export Frame Rate" (else from the time column)."""
    skeleton_name: str
    """The asset name (the part of "Skeleton:Hip" before the colon)."""
    bone_names: tuple[str, ...]
    """(B) bone names without the asset prefix, in file order."""
    bone_positions: np.ndarray
    """(T, B, 3) float64 metres, Z-up world; NaN where the file has empty cells."""
    bone_rotations: np.ndarray | None
    """(T, B, 4) wxyz global bone orientations in the Z-up world (R_world_bone), NaN where empty;
    None when the export has no quaternions."""
    joints_world: np.ndarray
    """(T, 22, 3) float64 metres: SMPL joints (module docstring for the mapping); NaN where the
    source bones are missing."""
    joint_valid: np.ndarray
    """(T, 22) bool: joints_world is finite."""
    source_bones: tuple[str, ...]
    """(22) Motive bone each SMPL joint's position comes from; "" for a synthesized joint."""
    synthesized_joints: tuple[str, ...]
    """SMPL joints made up from neighbours (module docstring)."""
    units: str
    """"m", "cm" or "mm": the file's length unit."""
    units_guessed: bool
    """True when the unit was guessed (no "Length Units" in the header and units="auto")."""
    up_axis: str
    """"y" or "z": the file's up axis."""
    capture_start_utc_ns: int | None
    """UTC ns of "Capture Start Time" (with `timezone`), None if absent."""
    start_utc_ns: int
    """UTC ns of Time = 0 after `start_utc` and `offset_s`."""
    metadata: dict[str, str] = field(default_factory=dict)
    """The header's key/value pairs as written."""
    source_path: str = ""
    """The CSV the take came from."""

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.t_utc_ns.shape[0])


# ----------------------------------------------------------------------------------------------
# time


_START_RE = re.compile(
    r"^\s*(\d{4})-(\d{1,2})-(\d{1,2})[ T]+(\d{1,2})[.:](\d{2})[.:](\d{2})(?:[.:,](\d{1,9}))?"
    r"\s*([AaPp])?\.?\s*(?:[Mm]\.?)?\s*$")


def _aware(naive: datetime, tz: str) -> datetime:
    """`naive` wall-clock time in time zone `tz` ("local", "UTC", "+HH:MM", an IANA name)."""
    s = tz.strip()
    if s.lower() == "local":
        return naive.astimezone()  # this machine's zone, DST included
    if s.upper() in ("UTC", "Z", "GMT"):
        return naive.replace(tzinfo=dt_timezone.utc)
    m = re.match(r"^(?:UTC)?([+-])(\d{1,2})(?::?(\d{2}))?$", s, re.IGNORECASE)
    if m:
        sign = 1 if m[1] == "+" else -1
        return naive.replace(tzinfo=dt_timezone(sign * timedelta(hours=int(m[2]),
                                                                 minutes=int(m[3] or 0))))
    from zoneinfo import ZoneInfo, ZoneInfoNotFoundError
    try:
        return naive.replace(tzinfo=ZoneInfo(s))
    except (ZoneInfoNotFoundError, ValueError):
        raise ValueError(f"unknown time zone {tz!r}; use local, UTC, +HH:MM or an IANA name"
                         ) from None


def parse_capture_start_time(text: str, timezone: str = "local") -> int:
    """UTC ns of a Motive "Capture Start Time" such as "2024-05-02 03.04.05.678 PM" (12 h clock
    with AM/PM or A.M./P.M., or a 24 h clock; ":" separators accepted), read as wall-clock time in
    `timezone` ("local", "UTC", "+HH:MM" or an IANA name). ValueError when malformed."""
    m = _START_RE.match(text)
    if m is None:
        raise ValueError(f"{text!r} is not a Motive time (YYYY-MM-DD hh.mm.ss.fff [AM|PM])")
    year, month, day, hour, minute, second = (int(m[i]) for i in range(1, 7))
    frac = m[7] or "0"
    ns = int(frac.ljust(9, "0")[:9])
    ampm = (m[8] or "").upper()
    if ampm:
        if not 1 <= hour <= 12:
            raise ValueError(f"{text!r}: hour {hour} with {ampm}M")
        hour = hour % 12 + (12 if ampm == "P" else 0)
    naive = datetime(year, month, day, hour, minute, second)
    aware = _aware(naive, timezone)
    epoch = datetime(1970, 1, 1, tzinfo=dt_timezone.utc)
    delta = aware - epoch
    return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + ns


def _iso_to_ns(text: str) -> int:
    s = text.strip()
    if s.endswith(("Z", "z")):
        s = s[:-1] + "+00:00"
    dt = datetime.fromisoformat(s)
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=dt_timezone.utc)
    frac_ns = 0
    m = re.search(r"\.(\d+)", s)
    if m:
        frac_ns = int(m[1].ljust(9, "0")[:9])
    whole = dt.replace(microsecond=0) - datetime(1970, 1, 1, tzinfo=dt_timezone.utc)
    return (whole.days * 86_400 + whole.seconds) * 1_000_000_000 + frac_ns


# ----------------------------------------------------------------------------------------------
# header


@dataclass
class _Header:
    metadata: dict[str, str]
    types: list[str]
    names: list[str]
    ids: list[str]
    components: list[str]
    axes: list[str]
    data_offset: int  # byte offset of the first data row


_FRAME_ROW = re.compile(rb'^\s*"?frame"?\s*,\s*"?time', re.IGNORECASE | re.MULTILINE)


def _read_header(raw: bytes, where: str) -> _Header:
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
        bom = 3
    else:
        bom = 0
    if not raw.lstrip()[:40].lower().startswith(b"format version"):
        raise InputFileError("is not a Motive CSV export (the first row does not start with "
                             "'Format Version')", path=where, field="line 1")
    m = _FRAME_ROW.search(raw)
    if m is None:
        raise InputFileError("has no 'Frame,Time (Seconds),...' column-header row", path=where,
                             field="header")
    end = raw.find(b"\n", m.start())
    end = len(raw) if end < 0 else end + 1
    text = raw[:end].decode("utf-8", errors="replace")
    rows = [r for r in csv.reader(io.StringIO(text))]
    meta_row = rows[0]
    metadata = {meta_row[i].strip(): meta_row[i + 1].strip()
                for i in range(0, len(meta_row) - 1, 2) if meta_row[i].strip()}
    labelled: dict[str, list[str]] = {}
    components: list[str] | None = None
    for r in rows[1:-1]:
        if not any(c.strip() for c in r):
            continue
        key = r[1].strip().lower() if len(r) > 1 else ""
        if r[0].strip() == "" and key in ("type", "name", "id", "parent"):
            labelled[key] = [c.strip() for c in r]
        elif r[0].strip() == "" and key == "":
            components = [c.strip() for c in r]
    axes = [c.strip() for c in rows[-1]]
    if "name" not in labelled or components is None:
        raise InputFileError("lacks the Name row or the Rotation/Position row above the "
                             "'Frame,Time' row (export with the header rows on)", path=where,
                             field="header")
    n = len(axes)

    def pad(r: list[str]) -> list[str]:
        return (r + [""] * n)[:n]

    return _Header(metadata, pad(labelled.get("type", [])), pad(labelled["name"]),
                   pad(labelled.get("id", [])), pad(components), axes, end + bom)


def _bone_key(full_name: str) -> tuple[str, str]:
    """("asset", "bone") of a column name: "Skeleton:Hip" -> ("Skeleton", "Hip");
    "Skeleton_Hip" (old exports) -> ("Skeleton", "Hip"); "Hip" -> ("", "Hip")."""
    if ":" in full_name:
        asset, bone = full_name.rsplit(":", 1)
        return asset, bone
    known = {normalize_joint_name(b) for names in _TABLE.values() for b in names}
    if "_" in full_name:
        asset, bone = full_name.rsplit("_", 1)
        if normalize_joint_name(bone) in known:
            return asset, bone
    return "", full_name


# ----------------------------------------------------------------------------------------------
# data


def _read_values(raw: bytes, offset: int, ncols: int, where: str) -> np.ndarray:
    """(T, ncols) float64 of the data rows; empty cells -> NaN."""
    import pyarrow as pa
    from pyarrow import csv as pacsv

    body = raw[offset:]
    if not body.strip():
        return np.zeros((0, ncols))
    names = [f"c{i}" for i in range(ncols)]
    try:
        table = pacsv.read_csv(
            io.BytesIO(body),
            read_options=pacsv.ReadOptions(column_names=names),
            parse_options=pacsv.ParseOptions(invalid_row_handler=None),
            convert_options=pacsv.ConvertOptions(column_types={n: pa.float64() for n in names},
                                                 null_values=[""], strings_can_be_null=False))
    except pa.ArrowInvalid as exc:
        msg = " ".join(str(exc).split())
        raise InputFileError(f"bad data row ({msg[:200]})", path=where, field="data") from None
    cols = [table.column(i).to_numpy(zero_copy_only=False) for i in range(ncols)]
    return np.stack([np.asarray(c, dtype=np.float64) for c in cols], axis=1)


def _guess_up(P: np.ndarray, idx: dict[str, int]) -> str:
    """"y" or "z": the axis along which the head (or neck/chest) is above the ankles."""
    top = next((idx[k] for k in ("head", "neck", "spine3") if k in idx), None)
    if top is None:
        return "y"
    feet = [idx[k] for k in ("left_ankle", "right_ankle") if k in idx]
    d = P[:, top] - np.nanmean(P[:, feet], axis=1)
    med = np.nanmedian(d, axis=0) if np.isfinite(d).any() else np.zeros(3)
    if not np.isfinite(med).all() or np.linalg.norm(med) == 0:
        return "y"
    return "z" if med[2] > abs(med[1]) else "y"


def _guess_units(P: np.ndarray, idx: dict[str, int]) -> str:
    top = next((idx[k] for k in ("head", "neck", "spine3") if k in idx), None)
    if top is None:
        return "m"
    d = np.linalg.norm(P[:, top] - P[:, idx["pelvis"]], axis=-1)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return "m"
    h = float(np.median(d))
    return "m" if h <= 3.0 else ("cm" if h <= 300.0 else "mm")


def _map_to_smpl(P: np.ndarray, idx: dict[str, int], bones: tuple[str, ...]
                 ) -> tuple[np.ndarray, tuple[str, ...], tuple[str, ...]]:
    """(T, 22, 3) SMPL joints from (T, B, 3) bone positions; source bones; synthesized names."""
    T = P.shape[0]
    J = np.full((T, smpl.NUM_JOINTS, 3), np.nan)
    src = [""] * smpl.NUM_JOINTS
    for name, b in idx.items():
        j = smpl.joint_index(name)
        J[:, j] = P[:, b]
        src[j] = bones[b]
    synth: list[str] = []

    def lerp(j: int, a: int, b: int, w: float) -> None:
        J[:, j] = (1.0 - w) * J[:, a] + w * J[:, b]
        synth.append(smpl.JOINT_NAMES[j])

    if "neck" not in idx:
        if "head" not in idx:
            raise ValueError("neck/head")
        top = smpl.SPINE3 if "spine3" in idx else smpl.PELVIS
        lerp(smpl.NECK, top, smpl.HEAD, 0.5 if top == smpl.SPINE3 else 0.8)
    if "spine1" not in idx:
        lerp(smpl.SPINE1, smpl.PELVIS, smpl.NECK, 1.0 / 3.0)
    if "spine3" not in idx:
        lerp(smpl.SPINE3, smpl.PELVIS, smpl.NECK, 2.0 / 3.0)
    lerp(smpl.SPINE2, smpl.SPINE1, smpl.SPINE3, 0.5)
    if "head" not in idx:
        lerp(smpl.HEAD, smpl.NECK, smpl.NECK, 0.0)
    for side in ("left", "right"):
        collar, shoulder = smpl.joint_index(f"{side}_collar"), smpl.joint_index(f"{side}_shoulder")
        if f"{side}_collar" not in idx:
            lerp(collar, smpl.SPINE3, shoulder, 0.5)
        foot, ankle = smpl.joint_index(f"{side}_foot"), smpl.joint_index(f"{side}_ankle")
        if f"{side}_foot" not in idx:
            lerp(foot, ankle, ankle, 0.0)
    order = {n: i for i, n in enumerate(smpl.JOINT_NAMES)}
    return J, tuple(src), tuple(sorted(set(synth), key=order.__getitem__))


def read_motive_csv(path: str | Path, *, skeleton: str | None = None, units: Units = "auto",
                    up_axis: UpAxis = "auto", timezone: str = "local",
                    start_utc: str | None = None, offset_s: float = 0.0) -> MotiveTake:
    """Read one skeleton of a Motive CSV export (module docstring for the layout and conventions).

    Args:
        path: the CSV file.
        skeleton: the asset name when the file holds several skeletons (default: the only one).
        units: "auto" (the header's "Length Units", else guessed), "m", "cm" or "mm".
        up_axis: "auto", "y" (Motive's default) or "z".
        timezone: the capture PC's time zone for "Capture Start Time" ("local", "UTC", "+HH:MM",
            an IANA name).
        start_utc: ISO-8601 UTC time of Time = 0, replacing "Capture Start Time".
        offset_s: seconds added to every frame time (after `start_utc`).

    Raises `InputFileError` (one line: file and field) for a file that is not such an export, has
    no skeleton bones, lacks joints, has a bad data row or no start time.
    """
    p = Path(path)
    where = str(p)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputFileError(f"cannot be read ({exc.strerror or exc})", path=where) from None
    if units not in ("auto", "m", "cm", "mm"):
        raise ValueError(f"units must be auto, m, cm or mm; got {units!r}")
    if up_axis not in ("auto", "y", "z"):
        raise ValueError(f"up_axis must be auto, y or z; got {up_axis!r}")
    hdr = _read_header(raw, where)
    meta = hdr.metadata
    space = meta.get("Coordinate Space", "Global")
    if space.lower() != "global":
        raise InputFileError(f"has Coordinate Space {space!r}", path=where,
                             field="Coordinate Space", hint="export with Coordinate Space Global")

    # Bone columns: (asset, bone) -> {component.axis: column}
    columns: dict[tuple[str, str], dict[str, int]] = {}
    for c in range(2, len(hdr.axes)):
        kind = hdr.types[c].lower() if hdr.types[c] else "bone"
        if kind != "bone" or not hdr.names[c]:
            continue
        comp, ax = hdr.components[c].lower(), hdr.axes[c].upper()
        if comp not in ("rotation", "position") or ax not in ("X", "Y", "Z", "W"):
            continue
        columns.setdefault(_bone_key(hdr.names[c]), {})[f"{comp}.{ax}"] = c
    assets = sorted({a for a, _ in columns})
    if not columns:
        raise InputFileError("has no skeleton bone columns (Type 'Bone')", path=where,
                             field="Type", hint="export the skeleton with 'Bones' enabled")
    if skeleton is None:
        if len(assets) > 1:
            raise InputFileError(f"holds several skeletons ({', '.join(assets)})", path=where,
                                 field="Name", hint="choose one with --skeleton")
        asset = assets[0]
    else:
        if skeleton not in assets:
            raise InputFileError(f"has no skeleton {skeleton!r} (has: {', '.join(assets)})",
                                 path=where, field="--skeleton")
        asset = skeleton
    bone_cols = {b: cols for (a, b), cols in columns.items() if a == asset}
    bones = tuple(b for b in dict.fromkeys(
        _bone_key(hdr.names[c])[1] for c in range(2, len(hdr.axes))
        if _bone_key(hdr.names[c]) in columns and _bone_key(hdr.names[c])[0] == asset))
    for b in bones:
        if not all(f"position.{a}" in bone_cols[b] for a in "XYZ"):
            raise InputFileError(f"bone {asset}:{b} has no Position X/Y/Z columns", path=where,
                                 field="header")

    # SMPL anchors by name.
    norm = {normalize_joint_name(b): i for i, b in reversed(list(enumerate(bones)))}
    idx: dict[str, int] = {}
    for joint, candidates in _TABLE.items():
        for cand in candidates:
            if cand in norm:
                idx[joint] = norm[cand]
                break
    missing = [j for j in _REQUIRED if j not in idx]
    if "neck" not in idx and "head" not in idx:
        missing.append("neck/head")
    if missing:
        raise InputFileError(f"skeleton {asset!r} has no bone for SMPL {', '.join(missing)} "
                             f"(bones: {', '.join(bones)})", path=where, field="Name")

    values = _read_values(raw, hdr.data_offset, len(hdr.axes), where)
    T = values.shape[0]
    frame = np.nan_to_num(values[:, 0], nan=-1).astype(np.int64)
    time_s = values[:, 1]
    if T and not np.isfinite(time_s).all():
        bad = int(np.flatnonzero(~np.isfinite(time_s))[0])
        raise InputFileError(f"data row {bad + 1} has no time", path=where,
                             field="Time (Seconds)")
    P_file = np.stack([values[:, [bone_cols[b][f"position.{a}"] for a in "XYZ"]]
                       for b in bones], axis=1) if T else np.zeros((0, len(bones), 3))

    unit_word = meta.get("Length Units", "").strip().lower()
    if units != "auto":
        unit, guessed = units, False
    elif unit_word in _UNIT_WORDS:
        unit, guessed = _UNIT_WORDS[unit_word], False
    elif unit_word:
        raise InputFileError(f"unknown Length Units {meta['Length Units']!r}", path=where,
                             field="Length Units", hint="pass units explicitly (--units)")
    else:
        unit, guessed = _guess_units(P_file, idx), True
    P_file = P_file * _UNIT_SCALE[unit]
    up = _guess_up(P_file, idx) if up_axis == "auto" else up_axis

    _, P_world = to_z_up(np.array([1.0, 0.0, 0.0, 0.0]), P_file, up)
    rotations = None
    if meta.get("Rotation Type", "Quaternion").strip().lower() == "quaternion" and all(
            all(f"rotation.{a}" in bone_cols[b] for a in "XYZW") for b in bones) and T:
        q_xyzw = np.stack([values[:, [bone_cols[b][f"rotation.{a}"] for a in "XYZW"]]
                           for b in bones], axis=1)
        q = quat_xyzw_to_wxyz(q_xyzw)
        ok = np.isfinite(q).all(axis=-1) & (np.linalg.norm(np.nan_to_num(q), axis=-1) > 0)
        qn = quat_normalize(np.where(ok[..., None], q, np.array([1.0, 0.0, 0.0, 0.0])))
        rotations, _ = to_z_up(qn, np.zeros(3), up)
        rotations = np.where(ok[..., None], rotations, np.nan)

    try:
        joints, src, synth = _map_to_smpl(P_world, idx, bones)
    except ValueError:  # pragma: no cover - guarded by `missing` above
        raise InputFileError("has no neck or head bone", path=where, field="Name") from None

    cap_ns: int | None = None
    if "Capture Start Time" in meta and meta["Capture Start Time"]:
        try:
            cap_ns = parse_capture_start_time(meta["Capture Start Time"], timezone)
        except ValueError as exc:
            raise InputFileError(str(exc), path=where, field="Capture Start Time") from None
    if start_utc is not None:
        try:
            start_ns = _iso_to_ns(start_utc)
        except ValueError:
            raise InputFileError(f"{start_utc!r} is not an ISO-8601 time",
                                 field="--start-utc") from None
    elif cap_ns is not None:
        start_ns = cap_ns
    else:
        raise InputFileError("has no Capture Start Time", path=where, field="Capture Start Time",
                             hint="give the UTC time of the first frame with --start-utc")
    start_ns += int(round(offset_s * 1e9))
    t_ns = start_ns + np.round(time_s * 1e9).astype(np.int64)

    fps_text = meta.get("Export Frame Rate") or meta.get("Capture Frame Rate") or ""
    try:
        fps = float(fps_text)
    except ValueError:
        fps = float("nan")
    if not (np.isfinite(fps) and fps > 0):
        dt = np.diff(time_s)
        fps = float(1.0 / np.median(dt)) if dt.size and np.median(dt) > 0 else float("nan")
    if not (np.isfinite(fps) and fps > 0):
        raise InputFileError("has no Export Frame Rate and too few frames to measure one",
                             path=where, field="Export Frame Rate")
    return MotiveTake(
        t_utc_ns=t_ns, time_s=time_s, frame=frame, fps=fps, skeleton_name=asset,
        bone_names=bones, bone_positions=P_world, bone_rotations=rotations,
        joints_world=joints, joint_valid=np.isfinite(joints).all(axis=-1),
        source_bones=src, synthesized_joints=synth, units=unit, units_guessed=guessed,
        up_axis=up, capture_start_utc_ns=cap_ns, start_utc_ns=start_ns, metadata=dict(meta),
        source_path=where)


# ----------------------------------------------------------------------------------------------
# writer


def _fmt(x: float) -> str:
    return "" if not np.isfinite(x) else f"{x:.6f}"


def write_motive_csv(path: str | Path, positions: np.ndarray, *, bone_names: tuple[str, ...] =
                     MOTIVE_BONES, rotations_xyzw: np.ndarray | None = None, fps: float = 120.0,
                     skeleton: str = "Skeleton", units: Literal["m", "mm", "cm"] = "m",
                     capture_start: str = "2024-05-02 03.04.05.678 PM",
                     parents: dict[str, str] | None = MOTIVE_PARENTS, with_markers: bool = True,
                     format_version: str = "1.23", extra_metadata: dict[str, str] | None = None
                     ) -> Path:
    """Write a Motive-layout CSV (module docstring). positions: (T, B, 3) in the file's frame
    (Y-up) in `units`, NaN for an empty cell; rotations_xyzw: (T, B, 4) or None (identity);
    parents: bone -> parent for the Parent row (None: no Parent row); with_markers: add one
    "Bone Marker" and one "Marker" column group (ignored by the reader) as real exports have.
    Returns the path."""
    P = np.asarray(positions, dtype=np.float64)
    T, B, _ = P.shape
    Q = (np.broadcast_to([0.0, 0.0, 0.0, 1.0], (T, B, 4)) if rotations_xyzw is None
         else np.asarray(rotations_xyzw, dtype=np.float64))
    unit_word = {"m": "Meters", "mm": "Millimeters", "cm": "Centimeters"}[units]
    meta = {"Format Version": format_version, "Take Name": "Take 2024-05-02 03.04.05 PM",
            "Take Notes": "", "Capture Frame Rate": f"{fps:.6f}",
            "Export Frame Rate": f"{fps:.6f}", "Capture Start Time": capture_start,
            "Capture Start Frame": "1234", "Total Frames in Take": str(T),
            "Total Exported Frames": str(T), "Rotation Type": "Quaternion",
            "Length Units": unit_word, "Coordinate Space": "Global"}
    meta.update(extra_metadata or {})
    head = [x for kv in meta.items() for x in kv]
    types, names, ids, par, comps, axes = ([""], [""], [""], [""], [""], ["Frame"])
    types[0] = names[0] = ids[0] = par[0] = ""
    types.append("Type"), names.append("Name"), ids.append("ID"), par.append("Parent")
    comps.append(""), axes.append("Time (Seconds)")
    for i, b in enumerate(bone_names):
        for comp, axs in (("Rotation", "XYZW"), ("Position", "XYZ")):
            for a in axs:
                types.append("Bone"), names.append(f"{skeleton}:{b}"), ids.append(str(i + 1))
                par.append((parents or {}).get(b, "")), comps.append(comp), axes.append(a)
    if with_markers:
        for kind, name in (("Bone Marker", f"{skeleton}:WaistLFront"),
                           ("Marker", "Unlabeled 1000")):
            for a in "XYZ":
                types.append(kind), names.append(name), ids.append("99")
                par.append(""), comps.append("Position"), axes.append(a)
            if kind == "Bone Marker":
                types.append(kind), names.append(name), ids.append("99")
                par.append(""), comps.append("Marker Quality"), axes.append("")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n")
    w.writerow(head)
    buf.write("\r\n")
    w.writerow(types)
    w.writerow(names)
    w.writerow(ids)
    if parents is not None:
        w.writerow(par)
    w.writerow(comps)
    w.writerow(axes)
    for t in range(T):
        row = [str(t), f"{t / fps:.6f}"]
        for b in range(B):
            row += [_fmt(v) for v in Q[t, b]] + [_fmt(v) for v in P[t, b]]
        if with_markers:
            row += [_fmt(v) for v in P[t, 0] + 0.1] + ["1.0"] + ["", "", ""]
        w.writerow(row)
    out = Path(path)
    out.write_text(buf.getvalue(), encoding="utf-8")
    return out
