"""The fixed benchmark split of the Bandai Namco Research motion datasets 1 and 2 (BVH, 30 fps).

Clip names are `dataset-<d>_<content>_<style>_<id>.bvh` (the datasets' README), e.g.
`dataset-1_walk-back_not-confident_001.bvh`. The split is a rule on (dataset, content, style),
not a random draw, so it never changes with the file order, the machine or a seed:

- test: every clip of the held-out styles `TEST_STYLES` ("old" in dataset 1, "elderly" in
  dataset 2: the same concept in both), and every dataset-1 clip of the held-out contents
  `TEST_CONTENTS_1` (bow, kick, punch);
- dev: every remaining clip of the styles `DEV_STYLES` ("tired" / "exhausted") and of the
  dataset-1 contents `DEV_CONTENTS_1` (guide, call, slash);
- train: everything else.
Test wins over dev when both rules match (e.g. `dataset-1_guide_old_001` is test). A style or a
content held out is absent from train as a whole, so the dev and test figures measure generalisation
to an unseen style of moving (an older or a tired subject) and to unseen activities.

`DEV_MINI` is a small fixed subset of dev (8 clips, 1737 frames: about a minute at 30 fps)
covering walking, turning, running, waving, raising a hand and dataset-1's gestures, for quick
benchmark runs.

Paths are returned sorted by name; a root folder without the datasets raises `InputFileError`.
"""

from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from roshi_engine.errors import InputFileError

__all__ = [
    "SPLITS",
    "TEST_STYLES",
    "DEV_STYLES",
    "TEST_CONTENTS_1",
    "DEV_CONTENTS_1",
    "DEV_MINI",
    "ClipName",
    "parse_clip_name",
    "split_of",
    "bandai_namco_clips",
    "bandai_namco_split",
    "dev_mini",
    "resolve_split",
    "split_summary",
    "write_split_json",
]

SPLITS: tuple[str, ...] = ("train", "dev", "test")
"""The three splits of `bandai_namco_split`, in order ("dev-mini" is a subset of "dev")."""

TEST_STYLES: dict[str, frozenset[str]] = {"1": frozenset({"old"}), "2": frozenset({"elderly"})}
"""Styles held out into test, per dataset ("1", "2")."""
DEV_STYLES: dict[str, frozenset[str]] = {"1": frozenset({"tired"}), "2": frozenset({"exhausted"})}
"""Styles held out into dev, per dataset."""
TEST_CONTENTS_1: frozenset[str] = frozenset({"bow", "kick", "punch"})
"""Dataset-1 contents held out into test (all styles)."""
DEV_CONTENTS_1: frozenset[str] = frozenset({"guide", "call", "slash"})
"""Dataset-1 contents held out into dev (all styles not already in test)."""

DEV_MINI: tuple[str, ...] = (
    "dataset-1_guide_normal_001.bvh",
    "dataset-1_slash_normal_001.bvh",
    "dataset-1_walk_tired_001.bvh",
    "dataset-2_walk_exhausted_002.bvh",
    "dataset-2_walk-turn-left_exhausted_001.bvh",
    "dataset-2_run_exhausted_003.bvh",
    "dataset-2_wave-right-hand_exhausted_001.bvh",
    "dataset-2_raise-up-left-hand_exhausted_001.bvh",
)
"""The dev-mini clips (file names; each is in dev). Chosen by hand to cover the activities; if a
named clip is missing from a copy of the data, `dev_mini` uses the first dev clip (by name) of the
same dataset, content and style instead."""

_NAME_RE = re.compile(r"^dataset-(?P<d>[12])_(?P<content>[a-z-]+)_(?P<style>[a-z-]+)_"
                      r"(?P<id>\d+)\.bvh$")


@dataclass(frozen=True)
class ClipName:
    """The parts of a Bandai Namco clip name."""

    dataset: str
    """"1" or "2"."""
    content: str
    """The activity, e.g. "walk-turn-left"."""
    style: str
    """The style, e.g. "not-confident"."""
    take_id: int
    """The take number (the trailing digits)."""


def parse_clip_name(name: str) -> ClipName | None:
    """Parse `dataset-<d>_<content>_<style>_<id>.bvh`; None when `name` does not follow it.

    Contents and styles may contain hyphens but not underscores, so the split is unambiguous."""
    m = _NAME_RE.match(Path(name).name)
    if m is None:
        return None
    return ClipName(m["d"], m["content"], m["style"], int(m["id"]))


def split_of(name: str) -> str | None:
    """"train", "dev" or "test" for a clip name (the module docstring's rule); None when the name
    is not a Bandai Namco clip name."""
    c = parse_clip_name(name)
    if c is None:
        return None
    if c.style in TEST_STYLES[c.dataset] or (c.dataset == "1" and c.content in TEST_CONTENTS_1):
        return "test"
    if c.style in DEV_STYLES[c.dataset] or (c.dataset == "1" and c.content in DEV_CONTENTS_1):
        return "dev"
    return "train"


def bandai_namco_clips(root: str | Path) -> list[Path]:
    """All clip files under `root` (the folder holding dataset-1/ and dataset-2/, or either of
    them), sorted by file name. Raises `InputFileError` when there are none."""
    base = Path(root)
    if not base.is_dir():
        raise InputFileError("is not a folder", path=base, field="--mocap-root",
                             hint="point it at the folder holding dataset-1/ and dataset-2/")
    files = [p for p in base.rglob("dataset-*.bvh") if parse_clip_name(p.name) is not None]
    if not files:
        raise InputFileError("holds no Bandai Namco clips (dataset-<d>_<content>_<style>_<id>.bvh)",
                             path=base, field="--mocap-root")
    return sorted(files, key=lambda p: p.name)


def bandai_namco_split(root: str | Path) -> dict[str, list[Path]]:
    """{"train": [...], "dev": [...], "test": [...]}: the clips under `root` by `split_of`,
    each list sorted by file name. The three lists are disjoint and cover every clip."""
    out: dict[str, list[Path]] = {s: [] for s in SPLITS}
    for p in bandai_namco_clips(root):
        out[split_of(p.name)].append(p)  # type: ignore[index]
    return out


def dev_mini(root: str | Path) -> list[Path]:
    """The `DEV_MINI` clips under `root` (in `DEV_MINI` order), each replaced by the first dev clip
    of the same dataset/content/style when missing; clips with no replacement are left out.
    Raises `InputFileError` when none is found."""
    dev = bandai_namco_split(root)["dev"]
    by_name = {p.name: p for p in dev}
    out: list[Path] = []
    for name in DEV_MINI:
        if name in by_name:
            out.append(by_name[name])
            continue
        want = parse_clip_name(name)
        alt = [p for p in dev if (c := parse_clip_name(p.name)) is not None
               and (c.dataset, c.content, c.style) == (want.dataset, want.content, want.style)]
        if alt:
            out.append(alt[0])
    if not out:
        raise InputFileError("holds none of the dev-mini clips", path=root, field="--mocap-root")
    return out


def resolve_split(spec: str, root: str | Path) -> list[Path]:
    """Clips for a split spec: "train", "dev", "test" or "dev-mini", optionally prefixed with
    "bandai-namco:" (as on the `roshi eval` command line)."""
    name = spec.split(":", 1)[1] if spec.startswith("bandai-namco:") else spec
    if name == "dev-mini":
        return dev_mini(root)
    if name not in SPLITS:
        raise InputFileError(f"unknown split {name!r}; use train, dev, test or dev-mini",
                             field="DATASET")
    return bandai_namco_split(root)[name]


def split_summary(root: str | Path) -> dict[str, dict]:
    """Per split ("train", "dev", "test", "dev-mini"): {"count", "per_dataset": {"1": n, "2": n},
    "contents": {content: n}, "styles": {style: n}} (for docs/evaluation.md)."""
    splits = dict(bandai_namco_split(root))
    splits["dev-mini"] = dev_mini(root)
    out: dict[str, dict] = {}
    for s, paths in splits.items():
        names = [parse_clip_name(p.name) for p in paths]
        out[s] = {
            "count": len(paths),
            "per_dataset": dict(sorted(Counter(c.dataset for c in names).items())),
            "contents": dict(sorted(Counter(f"{c.dataset}:{c.content}" for c in names).items())),
            "styles": dict(sorted(Counter(f"{c.dataset}:{c.style}" for c in names).items())),
        }
    return out


def write_split_json(root: str | Path, out: str | Path) -> Path:
    """Write the split as JSON: {"rule": ..., "train"|"dev"|"test"|"dev-mini": [file names]};
    file names only, so the file does not depend on where the data lies. Returns `out`."""
    splits = bandai_namco_split(root)
    doc = {
        "dataset": "bandai-namco research motion datasets 1 and 2",
        "rule": {
            "test_styles": {k: sorted(v) for k, v in TEST_STYLES.items()},
            "test_contents_dataset_1": sorted(TEST_CONTENTS_1),
            "dev_styles": {k: sorted(v) for k, v in DEV_STYLES.items()},
            "dev_contents_dataset_1": sorted(DEV_CONTENTS_1),
        },
        **{s: [p.name for p in splits[s]] for s in SPLITS},
        "dev-mini": [p.name for p in dev_mini(root)],
    }
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    return path
