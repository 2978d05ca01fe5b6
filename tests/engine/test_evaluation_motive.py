"""OptiTrack Motive CSV reader: layout, units, axes, time, missing cells, bad files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from roshi_engine.body import topology as smpl
from roshi_engine.errors import InputFileError
from roshi_engine.evaluation.motive import (MOTIVE_BONES, parse_capture_start_time,
                                            read_motive_csv, write_motive_csv)
from roshi_engine.geometry.so3 import quat_multiply, rotvec_to_quat

# A standing subject in Motive's Y-up world facing +z (left = +x), metres.
REST_YUP = {
    "Hip": (0.0, 1.00, 0.0), "Ab": (0.0, 1.10, -0.01), "Chest": (0.0, 1.35, -0.02),
    "Neck": (0.0, 1.55, -0.02), "Head": (0.0, 1.65, 0.0),
    "LShoulder": (0.04, 1.50, -0.02), "LUArm": (0.18, 1.50, -0.03), "LFArm": (0.46, 1.50, -0.03),
    "LHand": (0.71, 1.50, -0.03), "LThigh": (0.09, 0.95, 0.0), "LShin": (0.10, 0.52, 0.01),
    "LFoot": (0.10, 0.09, -0.02), "LToe": (0.10, 0.02, 0.12),
}
for _k, _v in list(REST_YUP.items()):
    if _k.startswith("L"):
        REST_YUP["R" + _k[1:]] = (-_v[0], _v[1], _v[2])

START = "2024-05-02 03.04.05.678 PM"
START_UTC_PLUS2_NS = 1714655045678000000  # 2024-05-02 13:04:05.678 UTC


def _frames(T: int = 12) -> np.ndarray:
    """(T, 21, 3) Y-up metres: the rest pose walking along +z with a small bob."""
    rest = np.array([REST_YUP[b] for b in MOTIVE_BONES])
    t = np.arange(T)[:, None]
    shift = np.concatenate([0.01 * t, 0.02 * np.sin(t), 0.05 * t], axis=1)
    return rest[None] + shift[:, None, :]


def _write(tmp: Path, name: str = "take.csv", **kw) -> Path:
    P = kw.pop("positions", None)
    if P is None:
        P = _frames()
    return write_motive_csv(tmp / name, P, capture_start=kw.pop("capture_start", START), **kw)


def test_parse_layout_and_time(tmp_path):
    path = _write(tmp_path, fps=120.0)
    text = path.read_text()
    assert text.startswith("Format Version,1.23,Take Name,")
    assert "\n,Type,Bone," in text and "\n,Name,Skeleton:Hip," in text
    assert "\n,,Rotation,Rotation,Rotation,Rotation,Position," in text
    assert "\nFrame,Time (Seconds),X,Y,Z,W,X,Y,Z," in text
    take = read_motive_csv(path, timezone="+02:00")
    assert take.num_frames == 12 and take.fps == 120.0
    assert take.skeleton_name == "Skeleton" and take.bone_names == MOTIVE_BONES
    assert take.units == "m" and not take.units_guessed and take.up_axis == "y"
    assert take.capture_start_utc_ns == START_UTC_PLUS2_NS
    np.testing.assert_array_equal(take.t_utc_ns - START_UTC_PLUS2_NS,
                                  np.round(np.round(np.arange(12) / 120.0, 6) * 1e9))
    assert take.source_bones[smpl.LEFT_ELBOW] == "LFArm"
    assert take.source_bones[smpl.SPINE1] == "Ab" and take.source_bones[smpl.SPINE3] == "Chest"
    assert take.synthesized_joints == ("spine2",)
    assert take.joint_valid.all()


def test_axes_z_up(tmp_path):
    P = _frames()
    take = read_motive_csv(_write(tmp_path, positions=P), timezone="UTC")
    hip = P[:, MOTIVE_BONES.index("Hip")]
    # Y-up -> Z-up: (x, y, z) -> (x, -z, y)
    np.testing.assert_allclose(take.joints_world[:, smpl.PELVIS],
                               np.stack([hip[:, 0], -hip[:, 2], hip[:, 1]], axis=1), atol=1e-6)
    J = take.joints_world[0]
    assert J[smpl.HEAD, 2] > J[smpl.PELVIS, 2] > J[smpl.LEFT_KNEE, 2] > J[smpl.LEFT_ANKLE, 2]
    assert J[smpl.LEFT_WRIST, 0] > 0.6  # left stays +x
    # facing: file +z becomes world -y; toes are forward of the ankles
    assert J[smpl.LEFT_FOOT, 1] < J[smpl.LEFT_ANKLE, 1]
    np.testing.assert_allclose(J[smpl.SPINE2], 0.5 * (J[smpl.SPINE1] + J[smpl.SPINE3]))


def test_z_up_file_auto_detected(tmp_path):
    P = _frames()
    P_z = np.stack([P[..., 0], -P[..., 2], P[..., 1]], axis=-1)    # already Z-up
    a = read_motive_csv(_write(tmp_path, "y.csv", positions=P), timezone="UTC")
    b = read_motive_csv(_write(tmp_path, "z.csv", positions=P_z), timezone="UTC")
    assert b.up_axis == "z"
    np.testing.assert_allclose(a.joints_world, b.joints_world, atol=1e-6)


@pytest.mark.parametrize("units,scale", [("mm", 1000.0), ("cm", 100.0)])
def test_units(tmp_path, units, scale):
    P = _frames()
    a = read_motive_csv(_write(tmp_path, "m.csv", positions=P), timezone="UTC")
    b = read_motive_csv(_write(tmp_path, f"{units}.csv", positions=P * scale, units=units),
                        timezone="UTC")
    assert b.units == units
    np.testing.assert_allclose(a.joints_world, b.joints_world, atol=1e-6)
    # without a Length Units field the unit is guessed from the skeleton's size
    c = read_motive_csv(_write(tmp_path, f"g{units}.csv", positions=P * scale, units=units,
                               extra_metadata={"Length Units": ""}), timezone="UTC")
    assert c.units == units and c.units_guessed
    np.testing.assert_allclose(a.joints_world, c.joints_world, atol=1e-6)


def test_missing_cells_are_nan(tmp_path):
    P = _frames()
    P[3, MOTIVE_BONES.index("LHand")] = np.nan
    P[5, MOTIVE_BONES.index("Ab")] = np.nan
    take = read_motive_csv(_write(tmp_path, positions=P), timezone="UTC")
    assert not take.joint_valid[3, smpl.LEFT_WRIST]
    assert np.isnan(take.joints_world[3, smpl.LEFT_WRIST]).all()
    assert not take.joint_valid[5, smpl.SPINE1] and not take.joint_valid[5, smpl.SPINE2]
    assert take.joint_valid.sum() == 12 * 22 - 3


def test_rotations_xyzw_to_wxyz_z_up(tmp_path):
    P = _frames(3)
    q_file = rotvec_to_quat(np.array([0.0, 0.3, 0.0]))                   # wxyz, about file y
    Q = np.broadcast_to(q_file[[1, 2, 3, 0]], (3, len(MOTIVE_BONES), 4)).copy()
    take = read_motive_csv(_write(tmp_path, positions=P, rotations_xyzw=Q), timezone="UTC")
    want = quat_multiply(np.array([np.sqrt(0.5), np.sqrt(0.5), 0.0, 0.0]), q_file)
    np.testing.assert_allclose(take.bone_rotations[1, 0], want, atol=1e-6)
    # about file y (up) = about world z (up)
    np.testing.assert_allclose(quat_multiply(want, np.array([np.sqrt(0.5), -np.sqrt(0.5), 0, 0])),
                               rotvec_to_quat(np.array([0.0, 0.0, 0.3])), atol=1e-6)


def test_start_overrides_and_offset(tmp_path):
    path = _write(tmp_path)
    a = read_motive_csv(path, start_utc="2024-01-01T00:00:00.5Z")
    assert a.t_utc_ns[0] == 1704067200_500_000_000
    b = read_motive_csv(path, timezone="+02:00", offset_s=-0.25)
    assert b.t_utc_ns[0] == START_UTC_PLUS2_NS - 250_000_000
    c = read_motive_csv(path, timezone="Europe/Zurich")   # CEST in May: +02:00
    assert c.t_utc_ns[0] == START_UTC_PLUS2_NS


@pytest.mark.parametrize("text,utc", [
    ("2021-03-04 03.11.42.811 PM", "2021-03-04T15:11:42.811"),
    ("2018-10-05 12.05.03.445 P.M.", "2018-10-05T12:05:03.445"),
    ("2018-10-05 12.05.03.445 A.M.", "2018-10-05T00:05:03.445"),
    ("2023-07-01 23:59:59.5", "2023-07-01T23:59:59.500"),
    ("2023-07-01 08.00.00", "2023-07-01T08:00:00.000"),
])
def test_capture_start_formats(text, utc):
    from datetime import datetime, timezone
    want = datetime.fromisoformat(utc).replace(tzinfo=timezone.utc)
    assert parse_capture_start_time(text, "UTC") == round(want.timestamp() * 1000) * 1_000_000
    with pytest.raises(ValueError):
        parse_capture_start_time("yesterday", "UTC")


def test_old_underscore_names_and_aliases(tmp_path):
    P = _frames(4)
    names = tuple(b.replace("LUArm", "LeftUpperArm") for b in MOTIVE_BONES)
    path = _write(tmp_path, positions=P, bone_names=names, skeleton="Skel1", parents=None)
    text = path.read_text().replace("Skel1:", "Skel1_")
    path.write_text(text)
    take = read_motive_csv(path, timezone="UTC")
    assert take.skeleton_name == "Skel1" and take.source_bones[smpl.LEFT_SHOULDER] == "LeftUpperArm"


def _error_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_bad_files(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("hello,world\n1,2\n")
    with pytest.raises(InputFileError) as e:
        read_motive_csv(p)
    assert "not a Motive CSV" in _error_line(e) and "x.csv" in str(e.value)

    good = _write(tmp_path).read_text()
    lines = good.split("\n")
    lines[9] = lines[9].replace("0.", "abc", 1)
    p.write_text("\n".join(lines))
    with pytest.raises(InputFileError) as e:
        read_motive_csv(p, timezone="UTC")
    assert "bad data row" in _error_line(e)

    p.write_text(good.replace("Coordinate Space,Global", "Coordinate Space,Local"))
    with pytest.raises(InputFileError, match="Coordinate Space"):
        read_motive_csv(p)

    p.write_text(good.replace(":LShin", ":LKneeX"))
    with pytest.raises(InputFileError) as e:
        read_motive_csv(p, timezone="UTC")
    assert "left_knee" in _error_line(e)

    p.write_text("\n".join(line.replace("Bone", "Rigid Body") if line.startswith(",Type") else line
                           for line in good.split("\n")))
    with pytest.raises(InputFileError, match="no skeleton bone"):
        read_motive_csv(p)

    two = good.replace(",Skeleton:LToe", ",Other:LToe")
    p.write_text(two)
    with pytest.raises(InputFileError, match="several skeletons"):
        read_motive_csv(p)
    with pytest.raises(InputFileError, match="no skeleton 'Nope'"):
        read_motive_csv(p, skeleton="Nope")

    p.write_text(good.replace(START, ""))
    with pytest.raises(InputFileError, match="start-utc"):
        read_motive_csv(p)
    assert read_motive_csv(p, start_utc="2024-01-01T00:00:00Z").num_frames == 12

    with pytest.raises(InputFileError, match="cannot be read"):
        read_motive_csv(tmp_path / "missing.csv")
