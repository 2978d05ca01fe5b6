"""Editing takes after the fact: trimming, splitting at markers, editing markers.

Nothing here changes recorded data in place. Trimming and splitting write NEW session folders
(the source is only read); marker edits are appended to `events.jsonl` as `marker_edit` events
(the original `marker` lines stay, so an edit can never lose what was recorded) and
`effective_markers` applies them in order.

A derived session (`trim_session`, `split_session`) holds the part of every time-stamped stream
inside [start, end] (UTC ns): samples/status/clock by their UTC time (arrival time where
`t_utc_ns` is -1), the raw link log by read time, events by time (plus a `note` naming the
source), Arrow files under `imports/` that have a `t_utc_ns` column by that column (others copied
as they are), `gt.npz` by `timestamps_ns`, and the calibration versions (a version applying
before the cut applies from the new start). Processing results (`pose/`, `retarget/`) are not
copied: they belong to the source's time range and are remade. Its manifest gets a new id,
state "closed", the cut's start/stop, and `extra.derived_from` =
`{"id", "path", "kind": "trim"|"split", "start_utc_ns", "end_utc_ns"}`.
"""

from __future__ import annotations

import json
import shutil
import uuid
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from roshi_engine.errors import RoshiError
from roshi_engine.session.manifest import (atomic_write_bytes, fsync_dir, read_manifest,
                                           utc_iso, write_manifest)
from roshi_engine.session.markers import (EVENTS_NAME, append_event_line, encode_event, read_events,
                                          resolve_at)

__all__ = ["effective_markers", "edit_marker", "trim_session", "split_session", "split_points"]

_STREAMS = ("samples.arrow", "status.arrow", "clock.arrow")
_SKIP_DIRS = {"pose", "retarget", "sync", ".reserve"}


# ------------------------------------------------------------------------------------------------
# markers
# ------------------------------------------------------------------------------------------------


def effective_markers(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Markers after applying `marker_edit` events in file order, sorted by time.

    Each marker is its `marker` event (t_utc_ns, kind, label, source, ...); an edited one has
    the new label/time and `"edited": True`. An edit targets the first
    current marker with `target_t_utc_ns` (and `target_label`, when given)."""
    current: list[dict[str, Any]] = []
    for e in events:
        if e.get("kind") == "marker":
            current.append(dict(e))
        elif e.get("kind") == "marker_edit":
            tt, tl = e.get("target_t_utc_ns"), e.get("target_label")
            for mk in current:
                if mk["t_utc_ns"] == tt and (tl is None or mk.get("label") == tl):
                    if e.get("action") == "delete":
                        current.remove(mk)
                    else:
                        if e.get("new_t_utc_ns") is not None:
                            mk["t_utc_ns"] = int(e["new_t_utc_ns"])
                        if e.get("new_label") is not None:
                            mk["label"] = str(e["new_label"])
                        mk["edited"] = True
                    break
    return sorted(current, key=lambda mk: mk["t_utc_ns"])


def edit_marker(session_dir: str | Path, *, target_t_utc_ns: int, target_label: str | None = None,
                new_label: str | None = None, new_at: str | None = None,
                delete: bool = False) -> dict[str, Any]:
    """Rename, move (`new_at`: seconds from the take start or ISO UTC) or delete one marker by
    appending a `marker_edit` event (fsynced); returns the event. RoshiError if no marker
    matches or the new time lies outside the take."""
    session_dir = Path(session_dir)
    manifest = read_manifest(session_dir)
    markers = effective_markers(read_events(session_dir))
    match = [mk for mk in markers if mk["t_utc_ns"] == int(target_t_utc_ns)
             and (target_label is None or mk["label"] == target_label)]
    if not match:
        raise RoshiError(f"{session_dir}: no marker at {target_t_utc_ns} ns"
                         + (f" labelled {target_label!r}" if target_label else ""), field="marker")
    if not delete and new_label is None and new_at is None:
        raise RoshiError("nothing to change: give a new label, a new time or delete", field="marker")
    fields: dict[str, Any] = {"target_t_utc_ns": int(target_t_utc_ns), "target_label": match[0]["label"],
                              "action": "delete" if delete else "edit"}
    if new_label is not None:
        if not new_label.strip() or "\n" in new_label or "\r" in new_label:
            raise RoshiError("must be a non-empty single line", field="--label")
        fields["new_label"] = new_label
    if new_at is not None:
        start = manifest["started_utc_ns"]
        stop = manifest["stopped_utc_ns"] or start
        t = resolve_at(new_at, start)
        if not start <= t <= max(stop, start):
            raise RoshiError(f"is {new_at!r}, outside the take", field="--at")
        fields["new_t_utc_ns"] = t
    line = encode_event("marker_edit", int(target_t_utc_ns), fields)
    append_event_line(session_dir / EVENTS_NAME, line, fsync=True)
    return json.loads(line)


# ------------------------------------------------------------------------------------------------
# trimming and splitting
# ------------------------------------------------------------------------------------------------


def _read_stream(path: Path) -> pa.Table:
    with ipc.open_stream(pa.memory_map(str(path), "r")) as reader:
        batches = []
        try:
            for b in reader:
                batches.append(b)
        except (pa.ArrowInvalid, OSError):
            pass  # a torn tail (a session being recorded): keep the complete batches
        return pa.Table.from_batches(batches, schema=reader.schema)


def _write_stream(path: Path, table: pa.Table) -> None:
    sink = pa.BufferOutputStream()
    with ipc.new_stream(sink, table.schema) as w:
        if table.num_rows:
            w.write_table(table)
    atomic_write_bytes(path, sink.getvalue().to_pybytes())


def _time_mask(table: pa.Table, start: int, end: int) -> np.ndarray | None:
    names = table.column_names
    if "t_utc_ns" in names:
        t = table.column("t_utc_ns").to_numpy().astype(np.int64)
        if "t_arrival_ns" in names:
            t = np.where(t < 0, table.column("t_arrival_ns").to_numpy().astype(np.int64), t)
    elif "t_arrival_ns" in names:
        t = table.column("t_arrival_ns").to_numpy().astype(np.int64)
    else:
        return None
    return (t >= start) & (t <= end)


def _cut_arrow(src: Path, dst: Path, start: int, end: int, *, stream: bool = True) -> None:
    try:
        table = _read_stream(src)
    except (pa.ArrowInvalid, OSError):
        shutil.copy2(src, dst)  # not an IPC stream: copy as it is
        return
    mask = _time_mask(table, start, end)
    if mask is not None:
        table = table.filter(pa.array(mask))
    _write_stream(dst, table)


def _cut_raw(src: Path, dst: Path, start: int, end: int) -> None:
    data = src.read_bytes()
    head = data[:10]
    out = bytearray(head)
    i = 10
    while i + 12 <= len(data):
        t = int.from_bytes(data[i:i + 8], "little")
        n = int.from_bytes(data[i + 8:i + 12], "little")
        if i + 12 + n > len(data):
            break
        if start <= t <= end:
            out += data[i:i + 12 + n]
        i += 12 + n
    atomic_write_bytes(dst, bytes(out))


def _cut_gt(src: Path, dst: Path, start: int, end: int) -> None:
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    t = arrays.get("timestamps_ns")
    if t is None:
        shutil.copy2(src, dst)
        return
    keep = (t >= start) & (t <= end)
    n = t.shape[0]
    for k, v in list(arrays.items()):
        if v.ndim >= 1 and v.shape[0] == n and k not in ("scored_joints",):
            arrays[k] = v[keep]
    np.savez(dst, **arrays)


def _cut_calibration(src_dir: Path, dst_dir: Path, start: int) -> None:
    dst_dir.mkdir(parents=True, exist_ok=True)
    for f in sorted(src_dir.iterdir()):
        if f.suffix == ".json" and f.name.startswith("v"):
            doc = json.loads(f.read_text())
            if isinstance(doc.get("applies_from_utc_ns"), int) and doc["applies_from_utc_ns"] < start:
                doc["applies_from_utc_ns"] = start
            atomic_write_bytes(dst_dir / f.name, json.dumps(doc, indent=1).encode())
        elif f.is_file():
            shutil.copy2(f, dst_dir / f.name)


def _copy_tree_cut(src: Path, dst: Path, start: int, end: int) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    for f in sorted(src.iterdir()):
        if f.is_dir():
            _copy_tree_cut(f, dst / f.name, start, end)
        elif f.suffix == ".arrow":
            _cut_arrow(f, dst / f.name, start, end)
        else:
            shutil.copy2(f, dst / f.name)


def trim_session(src: str | Path, out: str | Path, start_utc_ns: int, end_utc_ns: int, *,
                 kind: str = "trim") -> Path:
    """Write the part [start, end] of session `src` into the new session folder `out`
    (module docstring). `out` must not exist (or be empty). Returns `out`."""
    src, out = Path(src), Path(out)
    manifest = read_manifest(src)
    if manifest["state"] == "recording":
        raise RoshiError(f"{src}: the take is still being recorded; stop it first", field="state")
    start, end = int(start_utc_ns), int(end_utc_ns)
    t0 = manifest["started_utc_ns"]
    t1 = manifest["stopped_utc_ns"] or t0
    start, end = max(start, t0), min(end, t1)
    if end <= start:
        raise RoshiError(f"{src}: the cut [{start}, {end}] does not overlap the take", field="range")
    if out.exists() and any(out.iterdir()):
        raise RoshiError(f"{out}: exists and is not empty", field="--out")
    partial = out.with_name(out.name + ".partial")
    if partial.exists():
        shutil.rmtree(partial)
    partial.mkdir(parents=True)
    for name in _STREAMS:
        if (src / name).exists():
            _cut_arrow(src / name, partial / name, start, end)
    if (src / "raw" / "link.bin").exists():
        (partial / "raw").mkdir()
        _cut_raw(src / "raw" / "link.bin", partial / "raw" / "link.bin", start, end)
    lines = [encode_event("start", start, {"protocol": manifest["link"]["protocol"],
                                           "port": manifest["link"]["port"]}),
             encode_event("note", start, {"text": f"{kind} of {manifest['id']} ({src})"})]
    for e in read_events(src):
        if e["kind"] in ("start", "stop"):
            continue
        if start <= int(e["t_utc_ns"]) <= end:
            fields = {k: v for k, v in e.items() if k not in ("t_utc_ns", "kind")}
            lines.append(encode_event(e["kind"], int(e["t_utc_ns"]), fields))
    lines.append(encode_event("stop", end, {"samples": -1, "raw_bytes": -1}))
    atomic_write_bytes(partial / EVENTS_NAME, b"".join(lines))
    if (src / "imports").is_dir():
        _copy_tree_cut(src / "imports", partial / "imports", start, end)
    if (src / "calibration").is_dir():
        _cut_calibration(src / "calibration", partial / "calibration", start)
    if (src / "gt.npz").exists():
        _cut_gt(src / "gt.npz", partial / "gt.npz", start, end)
    new = dict(manifest)
    new["id"] = str(uuid.uuid4())
    new["created_utc"] = utc_iso(start)
    new["state"] = "closed"
    new["started_utc_ns"], new["stopped_utc_ns"] = start, end
    new["stop_reason"] = "stop"
    new["recovery"] = None
    extra = dict(new.get("extra") or {})
    extra.pop("pose", None)
    extra["derived_from"] = {"id": manifest["id"], "path": str(src.resolve()), "kind": kind,
                             "start_utc_ns": start, "end_utc_ns": end}
    new["extra"] = extra
    write_manifest(partial, new)
    if out.exists():
        out.rmdir()
    partial.rename(out)
    fsync_dir(out.parent)
    return out


def split_points(session_dir: str | Path) -> list[int]:
    """The (effective) marker times of a session, in order: where `split_session` cuts by default."""
    return [mk["t_utc_ns"] for mk in effective_markers(read_events(session_dir))]


def split_session(src: str | Path, out_root: str | Path, at_utc_ns: list[int] | None = None, *,
                  min_part_s: float = 1.0) -> list[Path]:
    """Split session `src` at `at_utc_ns` (default: its markers) into new sessions
    `<out_root>/<src name>_part01`, `_part02`, ... Parts shorter than `min_part_s` are skipped."""
    src = Path(src)
    manifest = read_manifest(src)
    t0 = manifest["started_utc_ns"]
    t1 = manifest["stopped_utc_ns"] or t0
    cuts = sorted(int(t) for t in (split_points(src) if at_utc_ns is None else at_utc_ns) if t0 < t < t1)
    if not cuts:
        raise RoshiError(f"{src}: no split point inside the take (add markers or give times)",
                         field="--at")
    bounds = [t0, *cuts, t1]
    out_root = Path(out_root)
    out_root.mkdir(parents=True, exist_ok=True)
    parts: list[Path] = []
    for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        if (b - a) / 1e9 < min_part_s:
            continue
        parts.append(trim_session(src, out_root / f"{src.name}_part{len(parts) + 1:02d}", a, b,
                                  kind="split"))
    return parts


