"""The processing queue behind `roshi process`: run one pose method over many takes.

`process_sessions(paths, method, config)`:
- each path is a session (a folder with `session.json`) or a folder of sessions (its immediate
  subfolders that are sessions, in name order); anything else is an input error for that path;
- takes run one after another; for each: `load_pose_inputs`, then skip when
  `<session>/pose/<method>/provenance.json` records the same `input_digest` and the same
  `config_identity` (params, seed, prior path; `MethodConfig.identity()`) unless `force`, else
  `run_method` and `save_pose_result`;
- a take that fails does not stop the queue: its `ProcessOutcome` says why ("input_error" for a
  `RoshiError` — bad or missing input, one line; "failed" for anything else). A cancel
  (`MethodCancelled`) stops the queue; the remaining takes are reported "cancelled".
- progress: `on_progress(index, total, session, fraction, message)` (index from 0) as each take
  advances, fed by the method's own progress.

`exit_code(outcomes)`: 0 when every take is done or skipped; 2 when every take failed and all with
input errors; else 1 (some take failed).
"""

from __future__ import annotations

import time
import traceback
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterable, Literal

from roshi_engine.errors import InputFileError, RoshiError

__all__ = ["ProcessOutcome", "expand_sessions", "process_sessions", "exit_code",
           "is_unchanged", "parse_params", "run_process_command"]

Status = Literal["done", "skipped", "input_error", "failed", "cancelled"]
ProgressFn = Callable[[int, int, Path, float, str], None]


@dataclass(frozen=True)
class ProcessOutcome:
    """What happened to one take."""

    session_dir: Path
    method: str
    status: Status
    """"done", "skipped" (unchanged inputs and params), "input_error", "failed", "cancelled"."""
    message: str = ""
    """One line: the error, or why it was skipped."""
    result_path: Path | None = None
    """The saved (or existing, when skipped) pose.npz."""
    frames: int = 0
    seconds: float = 0.0
    """Wall time of the method (s; 0 when skipped)."""
    duration_s: float = 0.0
    """Length of the take (s)."""
    detail: str = ""
    """Traceback of an unexpected failure."""

    @property
    def ok(self) -> bool:
        return self.status in ("done", "skipped")

    @property
    def real_time_factor(self) -> float | None:
        """Method wall time / take duration (None when not run)."""
        if self.status != "done" or self.duration_s <= 0:
            return None
        return self.seconds / self.duration_s

    def line(self) -> str:
        """One human line for the CLI."""
        s = self.session_dir
        if self.status == "done":
            rtf = self.real_time_factor
            return (f"done {s} ({self.method}, {self.frames} frames, {self.seconds:.2f} s"
                    + (f", real-time factor {rtf:.4f}" if rtf is not None else "")
                    + f") -> {self.result_path}")
        if self.status == "skipped":
            return f"skipped {s} ({self.method}): {self.message}"
        return f"{self.status.replace('_', ' ')} {s} ({self.method}): {self.message}"

    def to_json(self) -> dict[str, Any]:
        return {"session": str(self.session_dir), "method": self.method, "status": self.status,
                "message": self.message,
                "result": None if self.result_path is None else str(self.result_path),
                "frames": self.frames, "seconds": self.seconds, "duration_s": self.duration_s,
                "real_time_factor": self.real_time_factor}


def _is_session(p: Path) -> bool:
    return (p / "session.json").is_file()


def expand_sessions(paths: Iterable[str | Path]) -> list[Path | InputFileError]:
    """Sessions named by `paths` (a session, or a folder whose subfolders are sessions), in
    order, without repeats; a path that is neither gives an `InputFileError` in its place."""
    out: list[Path | InputFileError] = []
    seen: set[Path] = set()

    def add(p: Path) -> None:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            out.append(p)

    for raw in paths:
        p = Path(raw)
        if _is_session(p):
            add(p)
        elif p.is_dir():
            subs = sorted(q for q in p.iterdir() if q.is_dir() and _is_session(q))
            if not subs:
                out.append(InputFileError("is neither a session (no session.json) nor a folder "
                                          "of sessions", path=p))
            for q in subs:
                add(q)
        else:
            out.append(InputFileError("no such session folder", path=p))
    return out


def is_unchanged(session_dir: Path, method: str, input_digest: str, identity: str) -> Path | None:
    """The existing result path when its provenance has this digest and config identity."""
    from roshi_engine.pose.result import POSE_FILE, _read_provenance, result_dir
    folder = result_dir(session_dir, method)
    prov = _read_provenance(folder)
    if (prov is not None and (folder / POSE_FILE).is_file()
            and prov.get("method") == method and prov.get("input_digest") == input_digest
            and prov.get("config_identity") == identity):
        return folder / POSE_FILE
    return None


def process_sessions(paths: Iterable[str | Path], method: str, config: Any = None, *,
                     force: bool = False, rate_hz: float = 30.0, skeleton: Any = None,
                     on_progress: ProgressFn | None = None) -> list[ProcessOutcome]:
    """Run `method` over every take of `paths` (module docstring); one outcome per take (or
    bad path), in order. `config` a `MethodConfig` (default: defaults)."""
    from roshi_engine.pose.inputs import load_pose_inputs
    from roshi_engine.pose.methods import MethodCancelled, MethodConfig, resolve_method, run_method
    from roshi_engine.pose.result import save_pose_result

    config = config or MethodConfig()
    resolve_method(method)  # an unknown or unavailable method fails before the queue starts
    items = expand_sessions(paths)
    n = len(items)
    outcomes: list[ProcessOutcome] = []
    cancelled = False
    for i, item in enumerate(items):
        if isinstance(item, InputFileError):
            outcomes.append(ProcessOutcome(Path(item.path or ""), method, "input_error",
                                           str(item)))
            continue
        s = item
        if cancelled:
            outcomes.append(ProcessOutcome(s, method, "cancelled", "queue cancelled"))
            continue

        def progress(f: float, msg: str, _i: int = i, _s: Path = s) -> None:
            if on_progress is not None:
                on_progress(_i, n, _s, f, msg)
            if config.progress is not None:
                config.progress(f, msg)

        cfg = replace(config, progress=progress)
        try:
            progress(0.0, "loading inputs")
            inputs = load_pose_inputs(s, rate_hz=rate_hz, skeleton=skeleton)
            digest = inputs.input_digest()
            ident = config.identity()
            existing = None if force else is_unchanged(s, method, digest, ident)
            if existing is not None:
                progress(1.0, "unchanged")
                outcomes.append(ProcessOutcome(
                    s, method, "skipped", "already processed with the same inputs and "
                    "parameters (--force to redo)", existing, len(inputs),
                    duration_s=inputs.duration_s))
                continue
            t0 = time.perf_counter()
            result = run_method(method, inputs, cfg)
            wall = time.perf_counter() - t0
            prov = {**result.provenance, "input_digest": digest, "config_identity": ident,
                    "wall_s": wall,
                    "real_time_factor": wall / inputs.duration_s if inputs.duration_s else None}
            path = save_pose_result(s, replace(result, provenance=prov))
            progress(1.0, "saved")
            outcomes.append(ProcessOutcome(s, method, "done", "", path, len(inputs), wall,
                                           inputs.duration_s))
        except MethodCancelled:
            cancelled = True
            outcomes.append(ProcessOutcome(s, method, "cancelled", "cancelled"))
        except RoshiError as e:
            outcomes.append(ProcessOutcome(s, method, "input_error", str(e)))
        except Exception as e:  # noqa: BLE001 - one take's bug must not stop the queue
            msg = " ".join(f"{type(e).__name__}: {e}".split())
            outcomes.append(ProcessOutcome(s, method, "failed", msg,
                                           detail=traceback.format_exc()))
    return outcomes


def exit_code(outcomes: list[ProcessOutcome]) -> int:
    """0 all done/skipped; 2 every take failed with an input error; 1 otherwise."""
    if all(o.ok for o in outcomes):
        return 0
    if outcomes and all(o.status == "input_error" for o in outcomes):
        return 2
    return 1


def parse_params(items: Iterable[str]) -> dict[str, Any]:
    """`KEY=VALUE` strings -> dict; VALUE is parsed as JSON when it is JSON, else kept as text."""
    import json
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise RoshiError(f"is {item!r}; expected KEY=VALUE", field="--param")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def run_process_command(paths: list[str], method: str, *, prior: str | None = None,
                        device: str = "cpu", seed: int = 0, params: Iterable[str] = (),
                        force: bool = False, json_out: bool = False,
                        write: Callable[[str], None] | None = None) -> int:
    """`roshi process`: the queue with progress lines ("[i/n] SESSION: 40% message", at most
    one per 10 % step or new message), one result line per take, a summary; returns the exit
    code (`exit_code`)."""
    import json
    import sys

    from roshi_engine.pose.methods import MethodConfig

    def emit(line: str) -> None:
        (write or (lambda s: print(s, file=sys.stdout, flush=True)))(line)

    config = MethodConfig(device=device, prior_path=prior, seed=seed,  # type: ignore[arg-type]
                          params=parse_params(params))
    last: dict[int, tuple[int, str]] = {}

    def on_progress(i: int, n: int, s: Path, f: float, msg: str) -> None:
        step = int(f * 10)
        if last.get(i) == (step, msg):
            return
        last[i] = (step, msg)
        emit(f"[{i + 1}/{n}] {s}: {100 * f:3.0f}% {msg}")

    outcomes = process_sessions(paths, method, config, force=force, on_progress=on_progress)
    for o in outcomes:
        emit(o.line())
    counts = {k: sum(o.status == k for o in outcomes)
              for k in ("done", "skipped", "input_error", "failed", "cancelled")}
    emit(f"{method}: {counts['done']} done, {counts['skipped']} skipped, "
         f"{counts['input_error'] + counts['failed']} failed"
         + (f", {counts['cancelled']} cancelled" if counts["cancelled"] else ""))
    code = exit_code(outcomes)
    if json_out:
        emit(json.dumps({"method": method, "exit_code": code, "counts": counts,
                         "takes": [o.to_json() for o in outcomes]}))
    return code
