"""A calibration version added to a take while it is recorded (the studio's "Recalibrate now":
a calibrate job on the live take appends the manifest's extra.calibration) survives the
recorder's final manifest write."""

from __future__ import annotations

import json

from roshi_engine.link.profile import reference_profile
from roshi_engine.session.manifest import read_manifest, write_manifest
from roshi_engine.session.recorder import SessionRecorder


def test_calibration_added_mid_take_is_kept_at_close(tmp_path):
    d = tmp_path / "take"
    rec = SessionRecorder.create(d, profile=reference_profile(), protocol="binary",
                                 port="/dev/ttyACM0", timestamps={"method": "arrival"})
    # another process (the job worker) adds a version to the manifest on disk
    m = read_manifest(d)
    entry = {"version": 1, "method": "pose", "applies_from_utc_ns": int(m["started_utc_ns"]),
             "path": "calibration/v1.json", "status": "pass"}
    m.setdefault("extra", {})["calibration"] = [entry]
    m["extra"]["other"] = {"kept": True}
    write_manifest(d, m)
    rec.close()
    final = json.loads((d / "session.json").read_text())
    assert final["state"] == "closed"
    assert final["extra"]["calibration"] == [entry]
    assert final["extra"]["other"] == {"kept": True}


def test_close_without_outside_changes_is_unchanged(tmp_path):
    d = tmp_path / "take"
    rec = SessionRecorder.create(d, profile=reference_profile(), protocol="binary",
                                 port="/dev/ttyACM0", timestamps={"method": "arrival"})
    rec.close()
    final = read_manifest(d)
    assert final["state"] == "closed" and "calibration" not in final["extra"]
