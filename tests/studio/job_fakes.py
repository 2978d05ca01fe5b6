"""A fake engine client that queues jobs like the engine (job ids, `job` events) for the wizard,
jobs panel and playback tests (no engine process)."""

from __future__ import annotations

import threading
import time

from roshi_engine.link.segments import SEGMENTS
from roshi_engine.service import messages as m
from roshi_studio.qt_bridge import EngineBridge
from tests.studio.fakes import FakeClient, FakeConnector, state


class JobClient(FakeClient):
    """Answers job commands with {"job_id"} and pushes a `queued` event first (before the
    reply, as the engine may); `finish`/`fail`/`progress` push later events."""

    def __init__(self, get_state: dict | None = None, **kw) -> None:
        super().__init__(get_state, **kw)
        self.next_id = 1
        self.job_commands: dict[int, m.JobCommand] = {}
        self.answers: dict[str, dict] = {}
        """command type → result for non-job commands (session_info, list_sessions, ...)."""
        self.auto: dict[str, dict] = {}
        """job kind → result: such jobs end at once (done) before their reply."""
        self.lock = threading.Lock()

    def request(self, command: m.Command, timeout: float = 5.0) -> dict:
        if command.TYPE in self.failures:
            return super().request(command, timeout)
        if isinstance(command, m.JobCommand):
            self.requests.append(command)
            with self.lock:
                jid = self.next_id
                self.next_id += 1
                self.job_commands[jid] = command
            self._deliver(self.event(jid, "queued"))
            if command.TYPE in self.auto:
                self._deliver(self.event(jid, "running", fraction=0.5, message="working"))
                self._deliver(self.event(jid, "done", result=self.auto[command.TYPE]))
            return {"job_id": jid}
        if command.TYPE == "cancel_job":
            self.requests.append(command)
            self._deliver(self.event(command.job_id, "cancelled", message="cancelled"))
            return {"job_id": command.job_id, "state": "cancelled"}
        if command.TYPE == "list_jobs":
            self.requests.append(command)
            return {"jobs": []}
        if command.TYPE in self.answers:
            self.requests.append(command)
            return self.answers[command.TYPE]
        return super().request(command, timeout)

    def event(self, jid: int, st: str, **kw) -> m.JobEvent:
        cmd = self.job_commands[jid]
        return m.JobEvent(job_id=jid, kind=cmd.TYPE, state=st, args=cmd.body(), **kw)

    def _deliver(self, ev: m.Event) -> None:
        for cb in list(self.subscribers):
            cb(ev)

    def progress(self, jid: int, fraction: float | None, message: str = "") -> None:
        self.push(self.event(jid, "running", fraction=fraction, message=message)).join()

    def finish(self, jid: int, result: dict) -> None:
        self.push(self.event(jid, "done", fraction=1.0, message="done", result=result)).join()

    def fail(self, jid: int, error: str) -> None:
        self.push(self.event(jid, "failed", error=error)).join()

    def last_job(self, kind: str) -> tuple[int, m.JobCommand]:
        for jid in sorted(self.job_commands, reverse=True):
            if self.job_commands[jid].TYPE == kind:
                return jid, self.job_commands[jid]
        raise AssertionError(f"no {kind} job was sent")


def job_bridge(qtbot, client: JobClient | None = None, *more: FakeClient):
    """A started EngineBridge on a JobClient (waits until connected)."""
    client = client or JobClient(state())
    bridge = EngineBridge("/nonexistent", connect=FakeConnector(client, *more))
    bridge.start()
    qtbot.waitUntil(lambda: bridge.connected, timeout=5000)
    return bridge, client


def outcome(version: int = 3, method: str = "vision", bad: str | None = "left_forearm",
            t0_ns: int = 1_700_000_000_000_000_000) -> dict:
    """A `CalibrationOutcome.to_dict()`-shaped result: nine trackers, `bad` failing."""
    trackers = []
    for i, seg in enumerate(SEGMENTS, start=1):
        fail = seg == bad
        trackers.append({
            "tracker_id": i, "segment": seg, "tag_id": i - 1,
            "status": "fail" if fail else "pass",
            "reasons": [f"{seg}: 4 detections, need 10 \u2014 turn it toward the camera"]
            if fail else [],
            "num_samples": 4 if fail else 100 + i, "num_heading_samples": 30 if fail else 200,
            "inlier_ratio": 1.0, "dispersion_deg": 5.2, "heading_deg": 10.0 * i,
            "tilt_deg": 0.1, "heading_dispersion_deg": 1.0})
    return {"version": version, "method": method, "status": "fail" if bad else "pass",
            "applies_from_utc_ns": t0_ns, "path": f"/s/calibration/v{version}.json",
            "export_path": None, "notes": [], "source": {}, "trackers": trackers,
            "thresholds": {"min_bone_samples": 10, "min_heading_samples": 60}}


def wait_job(qtbot, client: JobClient, kind: str, timeout: int = 5000) -> tuple[int, m.JobCommand]:
    """Wait until a job of `kind` was sent; (job id, command)."""
    deadline = time.monotonic() + timeout / 1000
    while True:
        try:
            return client.last_job(kind)
        except AssertionError:
            if time.monotonic() > deadline:
                raise
            qtbot.wait(20)
