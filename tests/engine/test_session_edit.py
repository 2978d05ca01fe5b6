"""Trimming, splitting and marker edits write new sessions / append events; the source is kept."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from roshi_engine.errors import RoshiError
from roshi_engine.link.profile import reference_profile
from roshi_engine.link.samples import SampleBatch
from roshi_engine.session.edit import edit_marker, effective_markers, split_session, trim_session
from roshi_engine.session.manifest import read_manifest, write_manifest
from roshi_engine.session.markers import read_events
from roshi_engine.session.reader import open_session
from roshi_engine.session.recorder import SessionRecorder

START = 1_797_181_500_000_000_000
SEC = 1_000_000_000


def make_take(path: Path, length_s: int = 10) -> Path:
    rec = SessionRecorder.create(path, profile=reference_profile(), protocol="binary", port="sim",
                                 timestamps={})
    n = length_s * 100
    for tid in (1, 2):
        b = SampleBatch.empty(n)
        t = START + np.arange(n, dtype=np.int64) * 10_000_000
        b.tracker_id[:] = tid
        b.seq[:] = np.arange(n)
        b.t_arrival_ns[:] = t + 1_000_000
        b.t_utc_ns[:] = t
        rec.write_samples(b)
        rec.write_raw(b"x" * 10, int(t[0]))
    rec.marker("jump", START + 3 * SEC)
    rec.marker("sit", START + 7 * SEC)
    rec.close()
    m = read_manifest(path)
    m["started_utc_ns"], m["stopped_utc_ns"] = START, START + length_s * SEC
    write_manifest(path, m)
    (path / "imports" / "aria").mkdir(parents=True)
    (path / "imports" / "aria" / "floor.json").write_text('{"height_m": 0.0}')
    np.savez(path / "gt.npz", timestamps_ns=START + np.arange(300, dtype=np.int64) * 33_333_333,
             joints_world=np.zeros((300, 22, 3), np.float32), scored_joints=np.ones(22, bool))
    return path


def _digest(d: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(d.rglob("*")):
        if f.is_file():
            h.update(f.name.encode() + f.read_bytes())
    return h.hexdigest()


def test_trim_keeps_only_the_range_and_leaves_the_source(tmp_path: Path) -> None:
    src = make_take(tmp_path / "take")
    before = _digest(src)
    out = trim_session(src, tmp_path / "cut", START + 2 * SEC, START + 5 * SEC)
    assert _digest(src) == before
    s = open_session(out)
    t = s.samples().t_utc_ns
    assert t.min() >= START + 2 * SEC and t.max() <= START + 5 * SEC
    assert len(t) == 2 * 301
    man = read_manifest(out)
    assert man["id"] != read_manifest(src)["id"] and man["state"] == "closed"
    assert man["extra"]["derived_from"]["kind"] == "trim"
    assert [mk["label"] for mk in s.markers()] == ["jump"]
    assert (out / "imports" / "aria" / "floor.json").exists()
    with np.load(out / "gt.npz", allow_pickle=False) as z:
        assert z["timestamps_ns"].min() >= START + 2 * SEC and z["scored_joints"].shape == (22,)
    with pytest.raises(RoshiError):
        trim_session(src, tmp_path / "cut", START, START + SEC)  # exists, not empty


def test_split_at_markers(tmp_path: Path) -> None:
    src = make_take(tmp_path / "take")
    parts = split_session(src, tmp_path / "parts")
    assert [p.name for p in parts] == ["take_part01", "take_part02", "take_part03"]
    spans = [(read_manifest(p)["started_utc_ns"], read_manifest(p)["stopped_utc_ns"]) for p in parts]
    assert spans == [(START, START + 3 * SEC), (START + 3 * SEC, START + 7 * SEC),
                     (START + 7 * SEC, START + 10 * SEC)]
    total = sum(len(open_session(p).samples()) for p in parts)
    assert total >= 2000  # boundary samples may appear in two parts, none is lost


def test_marker_edits_are_appended_and_applied(tmp_path: Path) -> None:
    src = make_take(tmp_path / "take")
    edit_marker(src, target_t_utc_ns=START + 3 * SEC, new_label="hop")
    edit_marker(src, target_t_utc_ns=START + 7 * SEC, new_at="8.5")
    labels = [(mk["label"], mk["t_utc_ns"]) for mk in open_session(src).markers()]
    assert labels == [("hop", START + 3 * SEC), ("sit", START + 8_500_000_000)]
    edit_marker(src, target_t_utc_ns=START + 3 * SEC, delete=True)
    assert [mk["label"] for mk in effective_markers(read_events(src))] == ["sit"]
    kinds = [e["kind"] for e in read_events(src)]
    assert kinds.count("marker") == 2 and kinds.count("marker_edit") == 3  # originals kept
    with pytest.raises(RoshiError):
        edit_marker(src, target_t_utc_ns=START + 3 * SEC, new_label="x")  # deleted
    with pytest.raises(RoshiError):
        edit_marker(src, target_t_utc_ns=START + 8_500_000_000, new_at="99")


def test_cli_trim_split_marker(tmp_path: Path) -> None:
    src = make_take(tmp_path / "take")

    def roshi(*a: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "roshi_engine.cli", *a], capture_output=True, text=True)

    r = roshi("marker", str(src), "--edit", "3.05", "--label", "hop")
    assert r.returncode == 0, r.stderr
    r = roshi("marker", str(src), "--delete", "5")
    assert r.returncode == 2 and "no marker within 0.1 s" in r.stderr
    r = roshi("trim", str(src), "--from", "1", "--to", "4", "--out", str(tmp_path / "t"))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "t" / "session.json").read_text())["extra"]["derived_from"]["id"]
    r = roshi("split", str(src), "--out-root", str(tmp_path / "p"), "--at", "5")
    assert r.returncode == 0 and r.stdout.count("_part") == 2, r.stderr
