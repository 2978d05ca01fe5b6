"""Engine jobs: queued in order, run in a worker process, progress/result/error events, cancel."""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import pytest

from roshi_engine.service import messages as m
from roshi_engine.service import runtime as rt
from roshi_engine.service import server
from roshi_engine.service.client import EngineClient, EngineError
from roshi_engine.service.jobs import JobManager, JobRecord

from test_session_edit import SEC, START, make_take  # tests/engine is on sys.path (rootless)


def _wait(pred, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.02)


def test_job_manager_runs_fifo_and_reports(tmp_path: Path) -> None:
    src = make_take(tmp_path / "take")
    seen: list[tuple[int, str]] = []
    mgr = JobManager(lambda r: seen.append((r.job_id, r.state)))
    try:
        a = mgr.submit("trim_session", {"session": str(src), "out": str(tmp_path / "a"), "from_t": "1",
                                        "to_t": "4"})
        b = mgr.submit("split_session", {"session": str(src), "out_root": str(tmp_path / "parts"), "at": []})
        bad = mgr.submit("trim_session", {"session": str(tmp_path / "nope"), "out": str(tmp_path / "x"),
                                          "from_t": "0", "to_t": None})
        _wait(lambda: all(mgr.get(j.job_id).state in ("done", "failed") for j in (a, b, bad)))
        assert mgr.get(a.job_id).state == "done" and (tmp_path / "a" / "session.json").exists()
        assert mgr.get(a.job_id).result == {"path": str(tmp_path / "a")}
        assert len(mgr.get(b.job_id).result["paths"]) == 3
        rec = mgr.get(bad.job_id)
        assert rec.state == "failed" and "nope" in rec.error and "\n" not in rec.error
        order = list(dict.fromkeys(jid for jid, st in seen if st == "running"))
        assert order == [a.job_id, b.job_id, bad.job_id]
    finally:
        mgr.close()


def test_cancel_queued_and_running(tmp_path: Path) -> None:
    import sys
    slow = [sys.executable, "-c", "import time,sys; sys.stdin.readline(); "
            "print('{\"type\": \"progress\", \"fraction\": 0.1, \"message\": \"x\"}', flush=True); time.sleep(60)"]
    recs: list[JobRecord] = []
    mgr = JobManager(lambda r: recs.append(r), worker_cmd=slow)
    try:
        a = mgr.submit("process", {"sessions": []})
        b = mgr.submit("process", {"sessions": []})
        _wait(lambda: mgr.get(a.job_id).fraction == 0.1)
        assert mgr.cancel(b.job_id).state == "cancelled"
        mgr.cancel(a.job_id)
        _wait(lambda: mgr.get(a.job_id).state == "cancelled", timeout=20)
    finally:
        mgr.close()


@pytest.fixture()
def engine(tmp_path: Path):
    eng = server.Engine(tmp_path / "rt", log_stream=io.StringIO())
    t = threading.Thread(target=eng.serve, daemon=True)
    t.start()
    _wait(lambda: rt.read_engine_info(tmp_path / "rt") is not None, 10)
    c = EngineClient.connect(tmp_path / "rt", client="unit")
    yield eng, c
    c.close()
    eng.request_stop("test over")
    t.join(10)


def test_engine_job_commands(engine, tmp_path: Path) -> None:
    eng, c = engine
    src = make_take(tmp_path / "take")
    events: list[m.JobEvent] = []
    c.subscribe(lambda ev: events.append(ev) if isinstance(ev, m.JobEvent) else None)
    jid = c.request(m.TrimSession(session=str(src), out=str(tmp_path / "cut"), from_t="2", to_t="5"))["job_id"]
    _wait(lambda: any(e.job_id == jid and e.state == "done" for e in events))
    assert [e.state for e in events if e.job_id == jid][:2] == ["queued", "running"]
    jobs = c.request(m.ListJobs())["jobs"]
    assert jobs[0]["job_id"] == jid and jobs[0]["result"]["path"] == str(tmp_path / "cut")
    c.request(m.EditMarker(session=str(src), target_t_utc_ns=START + 3 * SEC, new_label="hop"), timeout=10)
    with pytest.raises(EngineError, match="no marker"):
        c.request(m.EditMarker(session=str(src), target_t_utc_ns=START + 4 * SEC, delete=True), timeout=10)
    with pytest.raises(EngineError, match="no such job"):
        c.request(m.CancelJob(job_id=999))
