"""The engine as its own process (`roshi engine`), driven over its socket with the virtual suit.

Real processes throughout: the engine, a client that gets SIGKILLed mid-take, the engine itself
SIGTERMed/SIGKILLed mid-take. Each test has its own temporary runtime folder
(ROSHI_RUNTIME_DIR), so nothing collides with a user's engine.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from roshi_engine.service import messages as m
from roshi_engine.service import runtime as rt
from roshi_engine.service.client import EngineClient, EngineError, ensure_engine
from roshi_engine.session.reader import open_session

from .conftest import REPO

ENGINE_CMD = [sys.executable, "-m", "roshi_engine.cli", "engine", "--runtime-dir"]
"""How a test starts an engine (the runtime folder is appended): the `roshi engine` command."""

CLIENT_SCRIPT = """
import sys, time
from roshi_engine.service import messages as m
from roshi_engine.service.client import EngineClient
c = EngineClient.connect(sys.argv[1], client="doomed-client")
c.request(m.StartSimulator(faults=False))
c.wait_for(m.TrackerStatusEvent, lambda e: sum(s.connected for s in e.statuses) == 9, timeout=20)
c.request(m.StartRecording(session_dir=sys.argv[2], subject="P02", notes="client killed"))
c.request(m.AddMarker("before the kill"))
print("recording", flush=True)
time.sleep(120)
"""


def _env(rt_dir: Path) -> dict[str, str]:
    return dict(os.environ, PYTHONPATH=str(REPO), ROSHI_RUNTIME_DIR=str(rt_dir))


class EngineProc:
    """An engine process on a temporary runtime folder."""

    def __init__(self, rt_dir: Path) -> None:
        self.rt_dir = rt_dir
        self.log_path = rt_dir.parent / f"{rt_dir.name}-engine.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen([*ENGINE_CMD, str(rt_dir)], stdout=self._log,
                                     stderr=subprocess.STDOUT, env=_env(rt_dir), cwd=REPO)
        self.clients: list[EngineClient] = []

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def client(self, timeout: float = 20.0, name: str = "pytest") -> EngineClient:
        """Connect (waiting for the engine to come up)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                c = EngineClient.connect(self.rt_dir, timeout=5.0, client=name)
                self.clients.append(c)
                return c
            except EngineError:
                if self.proc.poll() is not None or time.monotonic() > deadline:
                    raise AssertionError(f"engine did not answer:\n{self.log()}") from None
                time.sleep(0.05)

    def stop(self) -> None:
        for c in self.clients:
            c.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._log.close()


@pytest.fixture
def engine(tmp_path, monkeypatch):
    rt_dir = tmp_path / "rt"
    monkeypatch.setenv("ROSHI_RUNTIME_DIR", str(rt_dir))
    e = EngineProc(rt_dir)
    yield e
    e.stop()


def _all_connected(n: int = 9):
    return lambda ev: sum(s.connected for s in ev.statuses) == n


def _start_suit_and_record(c: EngineClient, session: Path, **kw) -> dict:
    c.request(m.StartSimulator(faults=False))
    c.wait_for(m.TrackerStatusEvent, _all_connected(), timeout=20)
    return c.request(m.StartRecording(session_dir=str(session), **kw))


def _wait_samples(c: EngineClient, n: int, timeout: float = 20.0) -> m.RecordingStateEvent:
    return c.wait_for(m.RecordingStateEvent, lambda e: e.recording and e.samples >= n,
                      timeout=timeout)


def test_record_a_take_through_the_engine(engine, tmp_path):
    c = engine.client()
    second = engine.client(name="second-view")  # several clients at once
    events: list[m.Event] = []
    second.subscribe(events.append)
    first = c.wait_for(m.TrackerStatusEvent)  # idle: the profile's 9 cards, none connected
    assert [s.tracker_id for s in first.statuses] == list(range(1, 10))
    link = c.request(m.StartSimulator(faults=False))
    assert link["connected"] and link["simulator"] and link["protocol"] == "binary"
    ev = c.wait_for(m.TrackerStatusEvent, _all_connected(), timeout=20)
    assert ev.summary.startswith("9/9 trackers")
    assert all(s.state == "OK" for s in ev.statuses), ev.statuses
    live = c.wait_for(m.LiveSamplesEvent, lambda e: len(e.quats) == 9, timeout=5)
    q = np.array(list(live.quats.values()))
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-3)
    assert all(live.t_ns >= t > 0 for t in live.arrival_ns.values())

    session = tmp_path / "take"
    with pytest.raises(EngineError, match="relative"):
        c.request(m.StartRecording(session_dir="relative/take"))
    res = c.request(m.StartRecording(session_dir=str(session), subject="P01",
                                     subject_id="S1", height_m=1.8, notes="engine e2e"))
    assert res["session_dir"] == str(session)
    with pytest.raises(EngineError, match="already recording"):
        c.request(m.StartRecording(session_dir=str(tmp_path / "other")))
    with pytest.raises(EngineError, match="stop the recording first"):
        c.request(m.DisconnectDongle())
    state = c.wait_for(m.RecordingStateEvent,
                       lambda e: e.recording and e.data_rate_bps > 0, timeout=10)
    assert state.session_dir == str(session)
    assert state.free_disk_bytes and state.free_disk_bytes > 0
    assert state.time_left_s and state.time_left_s > 0
    mk = c.request(m.AddMarker("jump"))
    assert mk["label"] == "jump"
    ident = c.request(m.Identify(4))
    assert ident["tracker_id"] == 4
    _wait_samples(c, 9 * 100 * 3)  # ~3 s of recording
    stop = c.request(m.StopRecording())
    assert stop["session_dir"] == str(session)
    after = c.wait_for(m.RecordingStateEvent, lambda e: not e.recording, timeout=5)
    assert [mi.label for mi in after.markers] == ["jump"]

    s = open_session(session)
    assert s.state == "closed" and not s.recovered
    assert s.manifest["subject"] == {"name": "P01", "id": "S1", "height_m": 1.8}
    assert [mi["label"] for mi in s.markers()] == ["jump"]
    n = len(s.samples())
    assert n == stop["samples"] >= 9 * 100 * 3  # ~9 trackers x 100 Hz x 3 s
    assert n <= 9 * 100 * stop["elapsed_s"] * 1.1 + 100  # nothing duplicated
    assert np.unique(s.samples().tracker_id).tolist() == list(range(1, 10))
    info = c.request(m.SessionInfo(str(session)), timeout=20)
    assert info["state"] == "closed" and info["markers"][0]["label"] == "jump"
    per = [t["samples"] for t in info["trackers"].values()]
    assert len(per) == 9 and max(per) - min(per) <= 0.05 * max(per), per
    assert all(95 < t["rate_hz"] < 105 for t in info["trackers"].values()), info["trackers"]
    listing = c.request(m.ListSessions(str(tmp_path)))
    assert [e["path"] for e in listing["sessions"]] == [str(session)]
    assert listing["sessions"][0]["state"] == "closed"

    # the other client saw the same story
    kinds = {e.TYPE for e in events}
    assert {"tracker_status", "live_samples", "recording_state", "link_state"} <= kinds
    assert any(isinstance(e, m.RecordingStateEvent) and e.recording for e in events)
    assert second.alive


def test_a_killed_client_does_not_stop_the_take(engine, tmp_path):
    engine.client().close()  # the engine is up
    session = tmp_path / "take"
    doomed = subprocess.Popen([sys.executable, "-c", CLIENT_SCRIPT, str(engine.rt_dir),
                               str(session)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=_env(engine.rt_dir), cwd=REPO)
    try:
        line = doomed.stdout.readline()
        assert line.strip() == "recording", doomed.stderr.read()
        time.sleep(0.5)
        doomed.send_signal(signal.SIGKILL)
        doomed.wait(10)
    finally:
        if doomed.poll() is None:
            doomed.kill()
    time.sleep(0.5)  # the take goes on without any client
    c = engine.client(name="reattached")
    state = c.request(m.GetState())
    assert state["recording"]["recording"] is True
    assert state["recording"]["session_dir"] == str(session)
    assert state["link"]["simulator"] is True
    ev = c.wait_for(m.RecordingStateEvent, lambda e: e.recording, timeout=5)
    n0 = ev.samples
    assert n0 > 0
    _wait_samples(c, n0 + 9 * 100)  # still writing after the reattach
    listing = c.request(m.ListSessions(str(tmp_path)))
    assert listing["sessions"][0]["recording"] and listing["sessions"][0]["live"]
    stop = c.request(m.StopRecording())
    s = open_session(session)
    assert s.state == "closed" and not s.recovered
    assert s.manifest["subject"]["name"] == "P02"
    assert [mi["label"] for mi in s.markers()] == ["before the kill"]
    samples = s.samples()
    assert len(samples) == stop["samples"] >= n0 + 9 * 100
    for tid in range(1, 10):  # no hole where the client died (generous for a loaded machine)
        t = np.sort(samples.t_arrival_ns[samples.tracker_id == tid])
        assert t.size > 100 and np.diff(t).max() < 1e9, tid


def _raw_connect(rt_dir: Path) -> tuple[socket.socket, rt.EngineInfo]:
    info = rt.read_engine_info(rt_dir)
    assert info is not None
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    s.connect(info.socket)
    return s, info


def _raw_reply(s: socket.socket) -> tuple[m.Message, int | None]:
    dec = m.FrameDecoder()
    while True:
        data = s.recv(65536)
        assert data, "connection closed before a reply"
        frames = dec.feed(data)
        if frames:
            return m.decode_payload(frames[0])


def _closed_by_peer(s: socket.socket) -> bool:
    try:
        while True:
            if not s.recv(65536):
                return True
    except (ConnectionResetError, BrokenPipeError):
        return True
    except socket.timeout:
        return False


def test_wrong_token_and_bad_messages_are_rejected(engine):
    good = engine.client()
    info = rt.read_engine_info(engine.rt_dir)
    st = os.stat(engine.rt_dir / rt.ENGINE_JSON)
    assert st.st_mode & 0o777 == 0o600
    assert os.stat(info.socket).st_mode & 0o777 == 0o600
    assert os.stat(engine.rt_dir).st_mode & 0o777 == 0o700
    assert json.loads((engine.rt_dir / rt.ENGINE_JSON).read_text())["pid"] == engine.proc.pid

    s, _ = _raw_connect(engine.rt_dir)  # wrong token
    s.sendall(m.encode_frame(m.Hello(token="0" * 64, client="intruder"), 1))
    reply, mid = _raw_reply(s)
    assert mid == 1 and isinstance(reply, m.Reply) and not reply.ok
    assert "wrong token" in reply.error
    assert _closed_by_peer(s)
    s.close()

    s, _ = _raw_connect(engine.rt_dir)  # anything before hello
    s.sendall(m.encode_frame(m.Shutdown(), 7))
    reply, mid = _raw_reply(s)
    assert mid == 7 and not reply.ok and "hello" in reply.error
    assert _closed_by_peer(s)
    s.close()

    s, _ = _raw_connect(engine.rt_dir)  # garbage
    s.sendall(m.HEADER.pack(5) + b"hello")
    reply, _ = _raw_reply(s)
    assert not reply.ok and "not JSON" in reply.error
    assert _closed_by_peer(s)
    s.close()

    # an authenticated client gets an error reply for a bad command and stays connected
    s, info = _raw_connect(engine.rt_dir)
    s.sendall(m.encode_frame(m.Hello(token=info.token, client="raw"), 1))
    reply, _ = _raw_reply(s)
    assert reply.ok and reply.result["protocol_version"] == m.PROTOCOL_VERSION
    bad = json.dumps({"v": m.PROTOCOL_VERSION, "type": "start_recording", "id": 2,
                      "body": {"session_dir": "/x", "height_m": "tall"}}).encode()
    s.sendall(m.HEADER.pack(len(bad)) + bad)
    dec = m.FrameDecoder()
    got = None
    while got is None:
        for p in dec.feed(s.recv(65536)):
            msg, mid = m.decode_payload(p)
            if isinstance(msg, m.Reply) and mid == 2:
                got = msg
    assert not got.ok and "height_m" in got.error
    s.close()

    # an EngineClient with a forged engine.json is refused with the engine's words
    forged = rt.EngineInfo(info.pid, info.socket, "f" * 64, info.version, info.started_utc)
    (engine.rt_dir / "forged").mkdir()
    rt.write_engine_info(engine.rt_dir / "forged", forged)
    with pytest.raises(EngineError, match="wrong token"):
        EngineClient.connect(engine.rt_dir / "forged", timeout=5)
    # none of this disturbed the good client
    assert good.request(m.Ping())["t_ns"] > 0
    assert good.alive


def _exits(proc: subprocess.Popen, timeout: float = 15.0) -> int:
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError("engine did not exit") from None


def test_sigterm_mid_take_closes_the_session(engine, tmp_path):
    c = engine.client()
    session = tmp_path / "take"
    _start_suit_and_record(c, session, subject="P03")
    c.request(m.AddMarker("mid"))
    _wait_samples(c, 9 * 100)
    closed = threading.Event()
    c.on_close(lambda reason: closed.set())
    engine.proc.send_signal(signal.SIGTERM)
    assert _exits(engine.proc) == 0, engine.log()
    assert closed.wait(5)  # the client learns that the engine went away
    s = open_session(session)
    assert s.state == "closed" and not s.recovered, s.manifest
    assert s.manifest["stop_reason"] == "stop"
    assert len(s.samples()) > 9 * 100
    assert [mi["label"] for mi in s.markers()] == ["mid"]
    assert not (engine.rt_dir / rt.ENGINE_JSON).exists()
    assert "signal SIGTERM" in engine.log()


def test_sigkill_mid_take_recovers_and_a_new_engine_starts(engine, tmp_path):
    c = engine.client()
    session = tmp_path / "take"
    _start_suit_and_record(c, session)
    _wait_samples(c, 9 * 100)
    engine.proc.send_signal(signal.SIGKILL)
    _exits(engine.proc)
    with pytest.raises(EngineError):
        c.wait_for(m.LinkStateEvent, lambda e: False, timeout=5)  # connection closed
    assert not c.alive
    assert (engine.rt_dir / rt.ENGINE_JSON).exists()  # stale, left by the killed engine
    s = open_session(session)
    assert s.recovered and s.state == "recovered"
    assert len(s.samples()) > 9 * 100 * 0.8
    # a client finds the stale files, cleans them and starts a fresh engine
    with pytest.raises(EngineError):
        ensure_engine(engine.rt_dir, start=False)
    fresh = ensure_engine(engine.rt_dir, command=[*ENGINE_CMD, str(engine.rt_dir)])
    try:
        assert fresh.process is not None and fresh.hello["pid"] == fresh.process.pid
        assert fresh.request(m.GetState())["recording"]["recording"] is False
        again = ensure_engine(engine.rt_dir)  # attaches, starts nothing
        assert again.process is None and again.hello["pid"] == fresh.hello["pid"]
        again.close()
        fresh.request(m.Shutdown())
        assert _exits(fresh.process) == 0
    finally:
        if fresh.process is not None and fresh.process.poll() is None:
            fresh.process.kill()
        fresh.close()
    assert not (engine.rt_dir / rt.ENGINE_JSON).exists()
