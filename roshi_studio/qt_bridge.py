"""The one object between the studio and the engine process.

`EngineBridge` owns the `EngineClient`. Events arrive on the client's reader thread; the bridge
hands each to the GUI thread through a queued signal and re-emits it there as a typed Qt signal
(`tracker_status`, `live_samples`, ...), so widgets never see another thread. Commands go out
on worker threads (`send`), and their replies come back as callbacks on the GUI thread, so the
GUI never blocks on the socket.

Engine death: the client's socket closing, or no event for `silence_s` (3 s) followed by an
unanswered ping, emits `engine_lost`. The bridge keeps the last event of each type (`last`),
so the widgets keep what they show, and restarts the engine with `ensure_engine` (backoff
0.25 s … 8 s); once a new engine answers it re-reads the state (`get_state`) and emits
`engine_restored`. A take survives a studio crash because it lives in the engine; the state
read on (re)connection shows a take in progress again.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import Any, Callable, Sequence

from PySide6.QtCore import QObject, Qt, QTimer, Signal, Slot

from roshi_engine.service import messages as msg

BACKOFF_S: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""Waits before successive engine (re)start attempts (s); the last repeats."""
SILENCE_S = 3.0
"""No event for this long → ping the engine; an unanswered ping means it is lost."""
PING_TIMEOUT_S = 2.0
"""How long a liveness ping may take (s)."""
WATCHDOG_MS = 250
"""How often the bridge checks the connection (ms)."""

_QUERY_TYPES = frozenset({msg.ListSessions.TYPE, msg.SessionInfo.TYPE, msg.EditMarker.TYPE})
"""Commands that may take long (reading sessions): sent on their own worker thread so they
never delay start/stop/marker."""

_EVENT_SIGNALS = {
    msg.TrackerStatusEvent.TYPE: "tracker_status",
    msg.LiveSamplesEvent.TYPE: "live_samples",
    msg.RecordingStateEvent.TYPE: "recording_state",
    msg.LinkStateEvent.TYPE: "link_state",
    msg.WarningEvent.TYPE: "warning",
    msg.ProgressEvent.TYPE: "progress",
    msg.ErrorEvent.TYPE: "error",
    msg.LogEvent.TYPE: "log",
    msg.JobEvent.TYPE: "job",
}
"""Event type → name of the bridge signal that re-emits it."""

_STATE_EVENTS = {"link": msg.LinkStateEvent, "recording": msg.RecordingStateEvent,
                 "tracker_status": msg.TrackerStatusEvent}
"""`get_state` result key → the event class its value is the body of."""


CLIENT_NAME = "roshi-studio"
"""How the studio introduces itself in hello (the engine's log names it)."""


def _default_connect(runtime_dir: str | None, start: bool,
                     command: Sequence[str] | None = None):
    from roshi_engine.service.client import ensure_engine
    return ensure_engine(runtime_dir, start=start, command=command, client=CLIENT_NAME)


class _Worker:
    """One daemon thread running submitted callables in order (a daemon, so a request stuck
    on a dead engine never holds the studio open at exit)."""

    def __init__(self, name: str) -> None:
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[[], Any]) -> None:
        if self._stopped:
            raise RuntimeError("worker stopped")
        self._q.put(fn)

    def stop(self) -> None:
        """Run nothing more that is queued; the running call finishes on its own."""
        self._stopped = True
        self._q.put(None)

    def _run(self) -> None:
        while True:
            fn = self._q.get()
            if fn is None or self._stopped:
                return
            try:
                fn()
            except Exception:  # noqa: BLE001 - the callables report their own errors
                pass


def _emit(signal, *args) -> None:
    """Emit from a worker/reader thread; the bridge may be gone already (studio closing)."""
    try:
        signal.emit(*args)
    except RuntimeError:  # the C++ object was deleted
        pass


class EngineBridge(QObject):
    """Owns the engine connection; re-emits engine events as Qt signals on the GUI thread.

    runtime_dir: the engine's runtime folder (None: the default, see service.runtime).
    start_engine: start an engine when none answers (else only attach).
    engine_command: argv that starts an engine (default: `python -m roshi_engine.cli engine`,
        see `service.client.engine_command`).
    connect: `(runtime_dir, start) -> EngineClient`, replacing `ensure_engine` altogether.
    silence_s: no event for this long → liveness ping.
    ping_timeout_s: an unanswered liveness ping after this long → engine lost.
    """

    tracker_status = Signal(object)
    """`TrackerStatusEvent`."""
    live_samples = Signal(object)
    """`LiveSamplesEvent`."""
    recording_state = Signal(object)
    """`RecordingStateEvent`."""
    link_state = Signal(object)
    """`LinkStateEvent`."""
    warning = Signal(object)
    """`WarningEvent`."""
    progress = Signal(object)
    """`ProgressEvent`."""
    error = Signal(object)
    """`ErrorEvent`."""
    log = Signal(object)
    """`LogEvent`."""
    job = Signal(object)
    """`JobEvent` (engine jobs: calibrate, process, export, ...)."""
    engine_connected = Signal(dict)
    """A (new) engine answers: the `get_state` result. Emitted on every (re)connection."""
    engine_lost = Signal(str)
    """The engine stopped answering (reason); the last state is kept in `last`."""
    engine_restored = Signal(dict)
    """After `engine_lost`: an engine answers again (the `get_state` result)."""
    engine_status = Signal(str)
    """One line about the connection for the status bar ("starting the engine…")."""

    _event_in = Signal(int, object)
    _reply_in = Signal(int, bool, object)
    _client_in = Signal(int, object, str)
    _lost_in = Signal(int, str)

    def __init__(self, runtime_dir: str | None = None, *, start_engine: bool = True,
                 engine_command: Sequence[str] | None = None,
                 connect: Callable[[str | None, bool], Any] | None = None,
                 silence_s: float = SILENCE_S, ping_timeout_s: float = PING_TIMEOUT_S,
                 parent: QObject | None = None) -> None:
        super().__init__(parent)
        self.runtime_dir = runtime_dir
        self.start_engine = start_engine
        self.engine_command = list(engine_command) if engine_command is not None else None
        self._connect = connect or (lambda d, s: _default_connect(d, s, self.engine_command))
        self.silence_s = float(silence_s)
        self.ping_timeout_s = float(ping_timeout_s)
        self.client = None
        self.info: dict = {}
        """The latest `get_state` result."""
        self.last: dict[str, Any] = {}
        """Event type → the last event of that type (kept across an engine loss)."""
        self.lost = False
        """True between `engine_lost` and `engine_restored`."""
        self.lost_count = 0
        self.attempt = 0
        self._gen = 0
        self._connecting = False
        self._closed = False
        self._started = False
        self._expect_exit = False
        self._last_event_mono = time.monotonic()
        self._ping_in_flight = False
        self._callbacks: dict[int, tuple[Callable | None, Callable | None]] = {}
        self._token = 0
        self._lock = threading.Lock()
        self._control = _Worker("roshi-bridge-control")
        self._query = _Worker("roshi-bridge-query")
        self._connector = _Worker("roshi-bridge-connect")
        self._event_in.connect(self._on_event, Qt.ConnectionType.QueuedConnection)
        self._reply_in.connect(self._on_reply, Qt.ConnectionType.QueuedConnection)
        self._client_in.connect(self._on_client, Qt.ConnectionType.QueuedConnection)
        self._lost_in.connect(self._on_lost, Qt.ConnectionType.QueuedConnection)
        self._watchdog = QTimer(self)
        self._watchdog.setInterval(WATCHDOG_MS)
        self._watchdog.timeout.connect(self._check)
        self._retry = QTimer(self)
        self._retry.setSingleShot(True)
        self._retry.timeout.connect(self._try_connect)

    # -- connection ---------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        """A client is connected and the engine answered its state."""
        return self.client is not None and not self.lost

    @property
    def started(self) -> bool:
        """`start` was called."""
        return self._started

    def start(self) -> None:
        """Connect (starting the engine if needed) in the background."""
        if self._started:
            return
        self._started = True
        self._watchdog.start()
        self._try_connect()

    def _try_connect(self) -> None:
        if self._closed or self._connecting or self.client is not None or self._expect_exit:
            return
        self._connecting = True
        self.attempt += 1
        gen = self._gen = self._gen + 1
        if self.attempt == 1 and not self.lost:
            self.engine_status.emit("connecting to the engine\u2026")
        else:
            self.engine_status.emit(f"restarting the engine (attempt {self.attempt})\u2026")

        def work() -> None:
            try:
                client = self._connect(self.runtime_dir, self.start_engine)
            except Exception as e:  # noqa: BLE001 - any failure: report and retry
                _emit(self._client_in, gen, None, str(e).splitlines()[0] if str(e) else repr(e))
                return
            try:
                state = client.request(msg.GetState(), timeout=5.0)
            except Exception as e:  # noqa: BLE001
                try:
                    client.close()
                finally:
                    _emit(self._client_in, gen, None, f"engine did not send its state: {e}")
                return
            if self._closed:
                client.close()
                return
            client.subscribe(lambda ev, g=gen: self._from_reader(g, ev))
            client.on_close(lambda reason, g=gen: _emit(self._lost_in, g, reason))
            _emit(self._client_in, gen, (client, state), "")

        self._connector.submit(work)

    @Slot(int, object, str)
    def _on_client(self, gen: int, payload, error: str) -> None:
        self._connecting = False
        if self._closed or gen != self._gen:
            if payload is not None:
                payload[0].close()
            return
        if payload is None:
            delay = BACKOFF_S[min(self.attempt - 1, len(BACKOFF_S) - 1)]
            self.engine_status.emit(f"engine not reachable ({error}); retrying in {delay:g} s")
            self._retry.start(int(delay * 1000))
            return
        client, state = payload
        self.client = client
        self.info = dict(state or {})
        self.attempt = 0
        self._last_event_mono = time.monotonic()
        self._ping_in_flight = False
        was_lost = self.lost
        self.lost = False
        self._apply_state(self.info)
        pid = (self.info.get("engine") or {}).get("pid", "?")
        self.engine_status.emit(f"engine connected (pid {pid})")
        self.engine_connected.emit(self.info)
        if was_lost:
            self.engine_restored.emit(self.info)

    def _apply_state(self, state: dict) -> None:
        """Re-emit the events embedded in a `get_state` result (link, recording,
        tracker_status bodies), so widgets show the engine's current state at once."""
        for key, cls in _STATE_EVENTS.items():
            value = state.get(key)
            if not isinstance(value, dict):
                continue
            try:
                ev = cls.from_body(value)
            except msg.ProtocolError:
                continue
            self._dispatch(ev)

    def _from_reader(self, gen: int, ev) -> None:
        """Called on the client's reader thread for every event (and None on close)."""
        self._last_event_mono = time.monotonic()
        if ev is not None:
            _emit(self._event_in, gen, ev)

    @Slot(int, object)
    def _on_event(self, gen: int, ev) -> None:
        if gen != self._gen or self._closed:
            return
        self._dispatch(ev)

    def _dispatch(self, ev) -> None:
        name = _EVENT_SIGNALS.get(getattr(ev, "TYPE", ""))
        if name is None:
            return
        self.last[ev.TYPE] = ev
        getattr(self, name).emit(ev)

    # -- liveness -----------------------------------------------------------------------------
    @Slot()
    def _check(self) -> None:
        c = self.client
        if c is None or self._closed:
            return
        if not getattr(c, "alive", True):
            self._mark_lost("the engine closed the connection")
            return
        quiet = time.monotonic() - self._last_event_mono
        if quiet > self.silence_s and not self._ping_in_flight:
            self._ping_in_flight = True
            gen = self._gen

            def pong(_r: dict) -> None:
                self._ping_in_flight = False
                self._last_event_mono = time.monotonic()

            def no_pong(err: str) -> None:
                self._ping_in_flight = False
                if gen == self._gen:
                    self._mark_lost(f"no answer for {quiet:.0f} s ({err})")

            self.send(msg.Ping(), pong, no_pong, timeout=self.ping_timeout_s)

    @Slot(int, str)
    def _on_lost(self, gen: int, reason: str) -> None:
        """The client's connection ended (reader thread → here, queued)."""
        if gen == self._gen and not self._closed:
            self._mark_lost(reason)

    def _mark_lost(self, reason: str) -> None:
        if self.client is None:
            return
        old, self.client = self.client, None
        self._gen += 1
        self._connector.submit(old.close)
        self.lost = True
        self.lost_count += 1
        self.attempt = 0
        if self._expect_exit:
            self.engine_status.emit("engine stopped")
            self.engine_lost.emit("the engine was stopped")
            return
        self.engine_status.emit(f"engine lost: {reason}")
        self.engine_lost.emit(reason)
        self._retry.start(int(BACKOFF_S[0] * 1000))

    # -- commands -----------------------------------------------------------------------------
    def send(self, command: msg.Command, on_result: Callable[[dict], None] | None = None,
             on_error: Callable[[str], None] | None = None, *, timeout: float = 5.0) -> None:
        """Send `command` without blocking; `on_result(result dict)` or `on_error(one line)`
        is called later on the GUI thread."""
        client = self.client
        with self._lock:
            self._token += 1
            token = self._token
            self._callbacks[token] = (on_result, on_error)
        if client is None or self._closed:
            QTimer.singleShot(0, lambda: self._on_reply(token, False, "the engine is not "
                                                        "connected"))
            return

        def work() -> None:
            try:
                result = client.request(command, timeout=timeout)
            except Exception as e:  # noqa: BLE001 - EngineError, timeouts, closed sockets
                text = str(e).splitlines()[0] if str(e) else type(e).__name__
                _emit(self._reply_in, token, False, text)
                return
            _emit(self._reply_in, token, True, result if isinstance(result, dict) else {})

        pool = self._query if command.TYPE in _QUERY_TYPES else self._control
        try:
            pool.submit(work)
        except RuntimeError:  # shut down
            self._callbacks.pop(token, None)

    @Slot(int, bool, object)
    def _on_reply(self, token: int, ok: bool, payload) -> None:
        with self._lock:
            cbs = self._callbacks.pop(token, None)
        if cbs is None or self._closed:
            return
        on_result, on_error = cbs
        if ok and on_result is not None:
            on_result(payload)
        elif not ok and on_error is not None:
            on_error(str(payload))

    def shutdown_engine(self, on_done: Callable[[], None] | None = None) -> None:
        """Ask the engine to exit (it closes any take cleanly) and do not restart it;
        `on_done()` is called on the GUI thread once it answered (or failed to)."""
        self._expect_exit = True
        self._retry.stop()

        def done(_r: object = None) -> None:
            if on_done is not None:
                on_done()

        self.send(msg.Shutdown(), done, lambda _e: done())

    # -- teardown -----------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect from the engine (which keeps running, and keeps recording)."""
        if self._closed:
            return
        self._closed = True
        self._watchdog.stop()
        self._retry.stop()
        client, self.client = self.client, None
        if client is not None:
            try:
                client.close()
            except Exception:  # noqa: BLE001 - closing a dead socket
                pass
        for pool in (self._control, self._query, self._connector):
            pool.stop()
