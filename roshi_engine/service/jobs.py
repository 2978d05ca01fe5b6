"""Long tasks of the engine (calibrate, process, export, retarget, trim, split, rerun) as jobs.

The engine never runs heavy work in its own process: recording lives there and must not stall.
`JobManager` keeps a FIFO queue and runs one job at a time in a worker process
(`python -m roshi_engine.service.job_worker`, niced) that reads the job as one JSON line on
stdin and writes JSON lines on stdout::

    {"type": "progress", "fraction": 0.25 | null, "message": "..."}
    {"type": "result", "result": {...}}          (last line on success)
    {"type": "error", "message": "...", "input": true | false}   (last line on failure)

Cancelling sends SIGTERM to the worker (it stops between steps; every result file is written
atomically, so a cancelled job leaves no half-written output) and SIGKILL after
`CANCEL_GRACE_S`. The job functions (`JOB_FUNCTIONS`) are the same library calls the CLI makes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["JOB_FUNCTIONS", "JobRecord", "JobManager", "run_job_function", "CANCEL_GRACE_S"]

CANCEL_GRACE_S = 5.0
Progress = Callable[[float | None, str], None]
Cancelled = Callable[[], bool]


# ------------------------------------------------------------------------------------------------
# the job functions (run inside the worker process)
# ------------------------------------------------------------------------------------------------


def _calibrate(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.calibration.session_calibration import calibrate_session
    progress(None, f"calibrating {a['session']}")
    method = None if a.get("method") in (None, "auto") else a["method"]
    out = calibrate_session(a["session"], method=method, from_t=a.get("from_t"))
    return {"lines": out.lines(), "outcome": out.to_dict()}


def _check_calibration(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.calibration.session_monitor import check_session_calibration
    progress(None, f"checking calibration of {a['session']}")
    report = check_session_calibration(a["session"])
    return {"lines": report.lines(), "status": report.status, "report": report.to_json()}


def _process(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.pose.methods import MethodConfig
    from roshi_engine.pose.process import process_sessions
    cfg = MethodConfig(device=a.get("device", "cpu"), prior_path=a.get("prior"),
                       progress=lambda f, msg: progress(f, msg), cancel=cancelled)
    outcomes = process_sessions(list(a["sessions"]), a["method"], cfg, force=bool(a.get("force")))
    return {"outcomes": [_jsonable(o) for o in outcomes]}


def _export(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.export import export_session
    progress(None, f"exporting {a['session']} as {a['format']}")
    path = export_session(a["session"], a["format"], a["out"], fps=float(a.get("fps", 30.0)),
                          method=a.get("method"))
    return {"path": str(path)}


def _retarget(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.export.retarget import retarget_session
    progress(None, f"retargeting {a['session']} to {a.get('robot', 'unitree_g1')}")
    import inspect
    extra = ({"progress": progress}
             if "progress" in inspect.signature(retarget_session).parameters else {})
    res = retarget_session(a["session"], robot=a.get("robot", "unitree_g1"), out=a["out"],
                           fps=float(a.get("fps", 30.0)), robot_model=a.get("robot_model"),
                           **extra)
    return _jsonable(res)


def _trim(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.session.edit import trim_session
    from roshi_engine.session.manifest import read_manifest
    from roshi_engine.session.markers import resolve_at
    man = read_manifest(a["session"])
    start = man["started_utc_ns"]
    t0 = resolve_at(a.get("from_t") or "0", start)
    t1 = resolve_at(a["to_t"], start) if a.get("to_t") else (man["stopped_utc_ns"] or start)
    progress(None, f"trimming {a['session']}")
    return {"path": str(trim_session(a["session"], a["out"], t0, t1))}


def _split(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.session.edit import split_session
    from roshi_engine.session.manifest import read_manifest
    from roshi_engine.session.markers import resolve_at
    start = read_manifest(a["session"])["started_utc_ns"]
    at = [resolve_at(t, start) for t in a.get("at") or ()] or None
    progress(None, f"splitting {a['session']}")
    return {"paths": [str(p) for p in split_session(a["session"], a["out_root"], at)]}


def _rerun(a: dict[str, Any], progress: Progress, cancelled: Cancelled) -> dict[str, Any]:
    from roshi_engine.viz.rerun_session import view_session, write_session_rrd
    progress(None, f"writing the rerun recording of {a['session']}")
    if a.get("spawn", True):
        return {"message": view_session(a["session"], a.get("out"), viewer=True)}
    return {"path": str(write_session_rrd(a["session"], a.get("out")))}


JOB_FUNCTIONS: dict[str, Callable[[dict[str, Any], Progress, Cancelled], dict[str, Any]]] = {
    "calibrate": _calibrate,
    "check_calibration": _check_calibration,
    "process": _process,
    "export": _export,
    "retarget": _retarget,
    "trim_session": _trim,
    "split_session": _split,
    "write_rerun": _rerun,
}
"""Job kind (the command's TYPE) → function(args, progress, cancelled) -> JSON-able result."""


def _jsonable(x: Any) -> Any:
    """Dataclasses/paths/numpy scalars → plain JSON values (best effort)."""
    import dataclasses

    import numpy as np
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)
                if not callable(getattr(x, f.name))}
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 64 else f"<array {x.shape}>"
    if isinstance(x, float) and x != x:
        return None
    if x is None or isinstance(x, (str, int, float, bool)):
        return x
    return str(x)


def run_job_function(kind: str, args: dict[str, Any], emit: Callable[[dict[str, Any]], None]) -> int:
    """Run one job in this process, reporting through `emit` (the worker's JSON lines).
    Returns the exit status: 0 done, 1 failed, 2 bad input, 3 cancelled."""
    from roshi_engine.errors import RoshiError
    stop = threading.Event()

    def on_term(signum: int, frame: Any) -> None:  # noqa: ARG001
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, on_term)
    last = [0.0]

    def progress(fraction: float | None, message: str) -> None:
        now = time.monotonic()
        if fraction is not None and fraction < 1.0 and now - last[0] < 0.2:
            return
        last[0] = now
        f = None if fraction is None else min(max(float(fraction), 0.0), 1.0)
        emit({"type": "progress", "fraction": f, "message": " ".join(str(message).split())})

    fn = JOB_FUNCTIONS.get(kind)
    if fn is None:
        emit({"type": "error", "message": f"unknown job kind {kind!r}", "input": True})
        return 2
    try:
        result = fn(args, progress, stop.is_set)
    except RoshiError as e:
        emit({"type": "error", "message": str(e), "input": True})
        return 3 if stop.is_set() else 2
    except ModuleNotFoundError as e:
        emit({"type": "error", "message": f"{kind} is not available in this build ({e})", "input": False})
        return 1
    except Exception as e:  # noqa: BLE001 - reported to the client
        import traceback
        traceback.print_exc(file=sys.stderr)
        emit({"type": "error", "message": f"{type(e).__name__}: {e}", "input": False})
        return 1
    if stop.is_set():
        emit({"type": "error", "message": "cancelled", "input": False})
        return 3
    emit({"type": "result", "result": _jsonable(result)})
    return 0


# ------------------------------------------------------------------------------------------------
# the engine side
# ------------------------------------------------------------------------------------------------


@dataclass
class JobRecord:
    """One job as the engine tracks it (its `JobEvent` body via `event_body`)."""

    job_id: int
    kind: str
    args: dict[str, Any]
    state: str = "queued"
    fraction: float | None = None
    message: str = ""
    result: dict[str, Any] | None = None
    error: str | None = None
    proc: subprocess.Popen | None = field(default=None, repr=False)
    cancel_requested: bool = False
    started_monotonic: float | None = None

    def event_body(self) -> dict[str, Any]:
        return {"job_id": self.job_id, "kind": self.kind, "state": self.state,
                "fraction": self.fraction, "message": self.message, "result": self.result,
                "error": self.error, "args": self.args}


class JobManager:
    """FIFO job queue, one worker process at a time. `notify(record)` is called (from the
    manager's threads) whenever a job changes; the engine posts it to its own thread."""

    def __init__(self, notify: Callable[[JobRecord], None], *, nice: int = 10,
                 worker_cmd: list[str] | None = None) -> None:
        self._notify = notify
        self._nice = nice
        self._worker_cmd = worker_cmd or [sys.executable, "-m", "roshi_engine.service.job_worker"]
        self._lock = threading.Lock()
        self._jobs: dict[int, JobRecord] = {}
        self._queue: list[int] = []
        self._next_id = 1
        self._wake = threading.Condition(self._lock)
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="roshi-jobs", daemon=True)
        self._thread.start()

    def submit(self, kind: str, args: dict[str, Any]) -> JobRecord:
        with self._lock:
            rec = JobRecord(job_id=self._next_id, kind=kind, args=dict(args))
            self._next_id += 1
            self._jobs[rec.job_id] = rec
            self._queue.append(rec.job_id)
            self._wake.notify_all()
        self._notify(rec)
        return rec

    def jobs(self) -> list[JobRecord]:
        with self._lock:
            return list(self._jobs.values())

    def get(self, job_id: int) -> JobRecord | None:
        with self._lock:
            return self._jobs.get(job_id)

    def cancel(self, job_id: int) -> JobRecord | None:
        with self._lock:
            rec = self._jobs.get(job_id)
            if rec is None:
                return None
            if rec.state == "queued":
                self._queue.remove(job_id)
                rec.state = "cancelled"
                rec.message = "cancelled before it started"
            elif rec.state == "running" and rec.proc is not None:
                rec.cancel_requested = True
                rec.message = "cancelling"
                try:
                    os.killpg(rec.proc.pid, signal.SIGTERM)
                except (ProcessLookupError, PermissionError):
                    pass
                threading.Timer(CANCEL_GRACE_S, self._kill, args=(rec,)).start()
        self._notify(rec)
        return rec

    def close(self) -> None:
        with self._lock:
            self._closed = True
            for jid in self._queue:
                self._jobs[jid].state = "cancelled"
            self._queue.clear()
            running = [r for r in self._jobs.values() if r.state == "running" and r.proc is not None]
            self._wake.notify_all()
        for r in running:
            r.cancel_requested = True
            self._kill(r)

    @staticmethod
    def _kill(rec: JobRecord) -> None:
        if rec.proc is not None and rec.proc.poll() is None:
            try:
                os.killpg(rec.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass

    def _run(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                rec = self._jobs[self._queue.pop(0)]
                rec.state = "running"
                rec.started_monotonic = time.monotonic()
            self._notify(rec)
            try:
                self._run_one(rec)
            except Exception as e:  # noqa: BLE001 - never let the queue thread die
                rec.state, rec.error = "failed", f"could not run the job: {type(e).__name__}: {e}"
            self._notify(rec)

    def _run_one(self, rec: JobRecord) -> None:
        nice = self._nice

        def pre() -> None:
            os.setsid()
            if nice:
                try:
                    os.nice(nice)
                except OSError:
                    pass
                # Linux autogroups: setsid() gave the worker a scheduling group of its own,
                # in which its nice value weighs nothing against other groups; nice the group
                try:
                    with open("/proc/self/autogroup", "w") as f:
                        f.write(str(nice))
                except OSError:
                    pass
                # SCHED_IDLE (Linux): the worker gets CPU only when capture, the engine and the
                # studio leave it idle, so a long process job never delays a sample or a repaint
                if hasattr(os, "sched_setscheduler") and hasattr(os, "SCHED_IDLE"):
                    try:
                        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
                    except OSError:
                        pass

        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", str(max(1, (os.cpu_count() or 2) - 1)))
        proc = subprocess.Popen(self._worker_cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, preexec_fn=pre, env=env)
        with self._lock:
            rec.proc = proc
            if rec.cancel_requested:
                os.killpg(proc.pid, signal.SIGTERM)
        assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
        err_tail: list[str] = []

        def read_err() -> None:
            for line in proc.stderr:  # type: ignore[union-attr]
                err_tail.append(line.rstrip())
                del err_tail[:-20]

        t_err = threading.Thread(target=read_err, daemon=True)
        t_err.start()
        try:
            proc.stdin.write(json.dumps({"kind": rec.kind, "args": rec.args}) + "\n")
            proc.stdin.close()
        except BrokenPipeError:
            pass
        final: dict[str, Any] | None = None
        for line in proc.stdout:
            try:
                obj = json.loads(line)
            except ValueError:
                continue
            if obj.get("type") == "progress":
                rec.fraction, rec.message = obj.get("fraction"), str(obj.get("message", ""))
                self._notify(rec)
            elif obj.get("type") in ("result", "error"):
                final = obj
        rc = proc.wait()
        t_err.join(timeout=1.0)
        if rec.cancel_requested:
            rec.state, rec.message = "cancelled", "cancelled"
        elif final is not None and final["type"] == "result" and rc == 0:
            rec.state, rec.fraction, rec.result = "done", 1.0, final.get("result")
            rec.message = "done"
        else:
            rec.state = "failed"
            if final is not None and final["type"] == "error":
                rec.error = str(final.get("message"))
            else:
                tail = err_tail[-1] if err_tail else ""
                rec.error = f"the job worker exited with status {rc}" + (f": {tail}" if tail else "")
