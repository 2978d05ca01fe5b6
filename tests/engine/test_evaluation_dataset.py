"""The fixed Bandai Namco benchmark split: rule, determinism, disjointness, dev-mini, JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from roshi_engine.errors import InputFileError
from roshi_engine.evaluation import dataset as ds

ROOT = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "motion" / "bandai-namco"
needs_data = pytest.mark.skipif(not (ROOT / "dataset-1").is_dir(),
                                reason="shared Bandai Namco data not present")


def test_parse_clip_name():
    c = ds.parse_clip_name("dataset-1_walk-back_not-confident_001.bvh")
    assert c == ds.ClipName("1", "walk-back", "not-confident", 1)
    assert ds.parse_clip_name("/x/dataset-2_raise-up-left-hand_elderly_017.bvh").take_id == 17
    assert ds.parse_clip_name("walk.bvh") is None
    assert ds.parse_clip_name("dataset-3_walk_normal_001.bvh") is None


@pytest.mark.parametrize("name,split", [
    ("dataset-1_walk_old_001.bvh", "test"),          # held-out style
    ("dataset-2_walk_elderly_004.bvh", "test"),
    ("dataset-1_bow_happy_001.bvh", "test"),         # held-out content
    ("dataset-1_bow_tired_001.bvh", "test"),         # test wins over dev
    ("dataset-1_guide_old_001.bvh", "test"),
    ("dataset-1_guide_happy_001.bvh", "dev"),
    ("dataset-1_run_tired_001.bvh", "dev"),
    ("dataset-2_run_exhausted_003.bvh", "dev"),
    ("dataset-2_run_tired_003.bvh", "train"),        # dataset-1 style names do not leak
    ("dataset-2_bow_normal_001.bvh", "train"),       # contents are held out in dataset 1 only
    ("dataset-1_walk_happy_002.bvh", "train"),
    ("notaclip.bvh", None),
])
def test_split_rule(name, split):
    assert ds.split_of(name) == split


def test_split_on_synthetic_tree(tmp_path):
    names = ["dataset-1_walk_old_001.bvh", "dataset-1_guide_normal_001.bvh",
             "dataset-1_walk_happy_001.bvh", "dataset-2_walk_exhausted_002.bvh", "readme.bvh"]
    for i, n in enumerate(names):
        d = tmp_path / ("dataset-1" if i < 3 else "dataset-2")
        d.mkdir(exist_ok=True)
        (d / n).write_text("")
    s = ds.bandai_namco_split(tmp_path)
    assert [p.name for p in s["test"]] == ["dataset-1_walk_old_001.bvh"]
    assert [p.name for p in s["dev"]] == ["dataset-1_guide_normal_001.bvh",
                                          "dataset-2_walk_exhausted_002.bvh"]
    assert [p.name for p in s["train"]] == ["dataset-1_walk_happy_001.bvh"]
    # dev-mini falls back on nothing missing being replaceable: only the two present clips
    assert [p.name for p in ds.dev_mini(tmp_path)] == ["dataset-1_guide_normal_001.bvh",
                                                        "dataset-2_walk_exhausted_002.bvh"]


def test_bad_root(tmp_path):
    with pytest.raises(InputFileError, match="holds no Bandai Namco clips"):
        ds.bandai_namco_split(tmp_path)
    with pytest.raises(InputFileError, match="not a folder"):
        ds.bandai_namco_split(tmp_path / "missing")
    with pytest.raises(InputFileError, match="unknown split"):
        ds.resolve_split("bandai-namco:val", tmp_path)


@needs_data
def test_real_split_counts_disjoint_and_deterministic():
    a = ds.bandai_namco_split(ROOT)
    b = ds.bandai_namco_split(ROOT)
    assert a == b
    sets = {k: {p.name for p in v} for k, v in a.items()}
    assert not (sets["train"] & sets["dev"]) and not (sets["train"] & sets["test"])
    assert not (sets["dev"] & sets["test"])
    total = len(ds.bandai_namco_clips(ROOT))
    assert sum(len(v) for v in sets.values()) == total
    # the documented counts (docs/evaluation.md)
    assert {k: len(v) for k, v in sets.items()} == {"train": 680, "dev": 115, "test": 105}
    train_styles = {ds.parse_clip_name(n).style for n in sets["train"]}
    assert not train_styles & {"old", "elderly", "tired", "exhausted"}
    train_contents_1 = {ds.parse_clip_name(n).content for n in sets["train"]
                        if n.startswith("dataset-1")}
    assert not train_contents_1 & (ds.TEST_CONTENTS_1 | ds.DEV_CONTENTS_1)


@needs_data
def test_real_dev_mini(tmp_path):
    mini = ds.dev_mini(ROOT)
    assert [p.name for p in mini] == list(ds.DEV_MINI)
    dev = {p.name for p in ds.bandai_namco_split(ROOT)["dev"]}
    assert all(p.name in dev for p in mini)
    assert len({(c.dataset, c.content) for c in map(ds.parse_clip_name, (p.name for p in mini))}) \
        == len(mini)
    out = ds.write_split_json(ROOT, tmp_path / "split.json")
    doc = json.loads(out.read_text())
    assert doc["dev-mini"] == list(ds.DEV_MINI)
    assert len(doc["train"]) == 680 and doc["rule"]["test_styles"]["2"] == ["elderly"]
    assert ds.resolve_split("bandai-namco:dev-mini", ROOT) == mini
