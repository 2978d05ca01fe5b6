"""Robot-readiness report: clean takes pass, injected violations fail their segment."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _retarget_synth import G1_DIR, synthetic_take

from roshi_engine.errors import InputFileError
from roshi_engine.export.retarget.ik import retarget_motion
from roshi_engine.export.retarget.model import load_robot_model
from roshi_engine.export.retarget.report import (READINESS_FORMAT, ReadinessThresholds, Segment,
                                                 format_report, load_readiness_report,
                                                 readiness_report, report_path,
                                                 segments_from_markers)
from roshi_engine.export.retarget.robots import UNITREE_G1

pytestmark = pytest.mark.skipif(not G1_DIR.is_dir(), reason=f"no G1 model at {G1_DIR}")

SEGS = [Segment("a", 0, 30), Segment("b", 30, 60), Segment("c", 60, 90)]


@pytest.fixture(scope="module")
def result():
    rm = load_robot_model(UNITREE_G1, G1_DIR)
    J, R, contacts, fps, _, _ = synthetic_take()
    return retarget_motion(J, R, contacts, fps, rm)


def _seg(report, label):
    return next(s for s in report["segments"] if s["label"] == label)


def test_clean_take_passes(result):
    rep = readiness_report(result, segments=SEGS)
    assert rep["format"] == READINESS_FORMAT and rep["pass"], rep["failures"]
    assert [s["pass"] for s in rep["segments"]] == [True, True, True]
    s = rep["summary"]
    assert s["joint_limit"]["frames"] == 0 and s["self_collision"]["frames"] == 0
    assert s["foot_skate_cm"]["max"] < 1.0 and s["penetration_cm"]["max"] < 0.5
    assert s["foot_skate_cm"]["planted_frames"] > 100
    json.dumps(rep, allow_nan=False)  # JSON-safe
    lines = format_report(rep)
    assert "PASS" in lines[0] and len(lines) == 5 + 3


def test_injected_joint_limit_violation_fails_its_segment(result):
    q = result.qpos.copy()
    k = 7 + result.joint_names.index("left_knee_joint")
    q[40:43, k] = result.model.model.jnt_range[1 + result.joint_names.index("left_knee_joint"), 1] \
        + np.radians(5.0)
    rep = readiness_report(result, segments=SEGS, qpos=q)
    assert not rep["pass"]
    b = _seg(rep, "b")
    assert not b["pass"] and b["joint_limit"]["frames"] == 3
    assert b["joint_limit"]["worst"] == "left_knee_joint"
    assert abs(b["joint_limit"]["max_excess_deg"] - 5.0) < 0.01
    assert any("joint limits" in f for f in b["failures"])
    assert _seg(rep, "a")["pass"]
    # the jump into and out of the violation also breaks the knee's speed limit
    assert b["velocity"]["frames"] >= 1 and b["velocity"]["worst"] == "left_knee_joint"


def test_injected_foot_slide_and_penetration_are_flagged(result):
    q = result.qpos.copy()
    q[65:75, 0] += np.linspace(0.0, 0.05, 10)   # the whole robot slides 5 cm: planted feet skate
    q[15:18, 2] -= 0.04                          # and sinks 4 cm into the floor
    rep = readiness_report(result, segments=SEGS, qpos=q)
    c = _seg(rep, "c")
    assert not c["pass"] and c["foot_skate_cm"]["max"] > 4.0
    assert any("skating" in f for f in c["failures"])
    a = _seg(rep, "a")
    assert not a["pass"] and 3.5 < a["penetration_cm"]["max"] < 4.5
    assert a["penetration_cm"]["frames"] == 3


def test_injected_self_collision_is_flagged(result):
    q = result.qpos.copy()
    names = result.joint_names
    # swing the left arm across the chest, into the torso
    q[5:8, 7 + names.index("left_shoulder_roll_joint")] = -1.5
    q[5:8, 7 + names.index("left_shoulder_pitch_joint")] = -0.3
    q[5:8, 7 + names.index("left_elbow_joint")] = 1.5
    rep = readiness_report(result, segments=SEGS, qpos=q)
    a = _seg(rep, "a")
    assert not a["pass"] and a["self_collision"]["frames"] >= 1
    assert any("torso_link" in p or "pelvis" in p for p in a["self_collision"]["pairs"])
    assert _seg(rep, "b")["self_collision"]["frames"] == 0


def test_tracking_threshold(result):
    th = ReadinessThresholds(max_tracking_cm=0.01)
    rep = readiness_report(result, segments=SEGS, thresholds=th)
    assert not rep["pass"]
    assert any("tracking residual" in f for s in rep["segments"] for f in s["failures"])


def test_segments_from_markers_and_chunks():
    t = 1_000_000_000 + np.arange(300) * 33_333_333
    marks = [{"t_utc_ns": int(t[100]), "label": "walk"}, {"t_utc_ns": int(t[250]), "label": "jump"},
             {"t_utc_ns": int(t[-1]) + 10**9, "label": "after the end"}]
    segs = segments_from_markers(t, marks, 30.0)
    assert [(s.label, s.start, s.end) for s in segs] == [("start", 0, 100), ("walk", 100, 250),
                                                         ("jump", 250, 300)]
    chunks = segments_from_markers(t, [], 30.0, segment_s=4.0)
    assert [(s.start, s.end) for s in chunks] == [(0, 120), (120, 240), (240, 300)]
    assert segments_from_markers(t[:0], [], 30.0) == []


def test_load_readiness_report(tmp_path, result):
    with pytest.raises(InputFileError, match="roshi retarget"):
        load_readiness_report(tmp_path, "unitree_g1")
    rep = readiness_report(result)
    path = report_path(tmp_path, "unitree_g1")
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(rep))
    back = load_readiness_report(tmp_path, "unitree_g1")
    assert back["pass"] == rep["pass"] and back["segments"][0]["label"] == "chunk 1"
    path.write_text(json.dumps({"format": "other"}))
    with pytest.raises(InputFileError, match="format"):
        load_readiness_report(tmp_path, "unitree_g1")
