"""Studio event-loop stall and live-view latency while a process job runs in the engine.

    python bench/studio_stall.py [--quick] [--json] [--method M] [--duration S]

Set-up: a synthetic take (`roshi synth --motion walk`, calibrated with `roshi calibrate`), an
engine process with its virtual suit streaming (9 trackers × 100 Hz), and the studio's main
window in this process (offscreen unless QT_QPA_PLATFORM is set) showing the live view.

Stall: a QTimer at 10 ms records when it fires; the largest interval between two ticks is
the longest the GUI thread was blocked (plus the 10 ms period). Measured while idle (the live
view streaming) and while a `process` job (forced, so it really runs) works on the take in the
engine's worker process. Target: ≤ 50 ms while the job runs.
Live-view latency: per new sample drawn, paint-done minus the sample's host arrival
(`BodyView.latencies_ns`), during the job.

With --json the last line is one JSON object.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import REPO, emit_json  # noqa: E402  (sets sys.path)

TARGET_STALL_MS = 50.0
"""The issue's target: the studio's event loop never blocks longer than this during a job."""
TICK_MS = 10
"""Interval of the probe timer (ms)."""


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH", "")) if p)
    env.setdefault("OMP_NUM_THREADS", "1")
    return env


def _cli(*args: str, timeout: float = 600) -> str:
    r = subprocess.run([sys.executable, "-m", "roshi_engine.cli", *args], capture_output=True,
                       text=True, env=_env(), timeout=timeout, cwd=str(REPO))
    if r.returncode != 0:
        raise RuntimeError(f"roshi {' '.join(args)} failed: {(r.stderr or r.stdout)[-600:]}")
    return r.stdout


def _engine_argv(rt_dir: Path) -> list[str]:
    return [sys.executable, "-c",
            "from roshi_engine.service.server import run_engine; import sys; "
            "sys.exit(run_engine(sys.argv[1]))", str(rt_dir)]


def _stats(intervals_ms: list[float]) -> dict:
    if not intervals_ms:
        return {"n": 0}
    a = sorted(intervals_ms)
    return {"n": len(a), "max": a[-1], "p99": a[min(len(a) - 1, int(0.99 * len(a)))],
            "median": statistics.median(a), "over_50ms": sum(1 for x in a if x > 50.0)}


def measure(session: Path, rt_dir: Path, work: Path, method: str, idle_s: float) -> dict:
    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    from PySide6.QtCore import QSettings, QTimer

    from roshi_engine.service import messages as m
    from roshi_studio.app import make_application
    from roshi_studio.qt_bridge import EngineBridge
    from roshi_studio.qt_main_window import MainWindow

    app = make_application()
    bridge = EngineBridge(str(rt_dir), engine_command=_engine_argv(rt_dir))
    settings = QSettings(str(work / "studio.ini"), QSettings.Format.IniFormat)
    w = MainWindow(bridge, settings, sessions_root=str(session.parent))
    w.resize(1280, 720)
    w.show()
    w.tabs.setCurrentWidget(w.live)
    ticks: list[float] = []
    phase = {"name": "warmup"}
    marks: dict[str, int] = {}
    res: dict = {}
    probe = QTimer()
    probe.setInterval(TICK_MS)
    probe.timeout.connect(lambda: ticks.append(time.perf_counter()))

    cpu: dict[str, tuple[float, float]] = {}

    def mark(name: str) -> None:
        marks[name] = len(ticks)
        cpu[name] = (time.perf_counter(), time.thread_time())

    def start_idle() -> None:
        w.live.body.latencies_ns.clear()
        mark("idle0")
        phase["name"] = "idle"
        QTimer.singleShot(int(idle_s * 1000), start_job)

    def start_job() -> None:
        mark("idle1")
        res["idle_latency"] = list(w.live.body.latencies_ns)
        w.live.body.latencies_ns.clear()
        phase["name"] = "job"
        res["job_t0"] = time.perf_counter()

        def running(ev: m.JobEvent) -> None:
            if ev.state == "running" and "job_running0" not in marks:
                mark("job_running0")
                res["job_running_t0"] = time.perf_counter()

        def done(ev: m.JobEvent) -> None:
            finish(None, ev)

        w.jobs.submit(m.Process(sessions=(str(session),), method=method, force=True),
                      on_done=done, on_failed=lambda e: finish(e, None), on_change=running)

    def finish(error: str | None, ev) -> None:
        mark("job1")
        res["job_t1"] = time.perf_counter()
        res["job_latency"] = list(w.live.body.latencies_ns)
        if error:
            res["error"] = error
        probe.stop()
        app.quit()

    def connected(_s: dict) -> None:
        if "connected" in marks:
            return
        mark("connected")
        bridge.send(m.StartSimulator(faults=False), None,
                    lambda e: finish(f"start_simulator failed: {e}", None))

    def status(ev) -> None:
        if "suit" not in marks and sum(1 for s in ev.statuses if s.connected) == 9:
            mark("suit")
            QTimer.singleShot(1500, start_idle)  # plots built, stream steady

    bridge.engine_connected.connect(connected)
    bridge.tracker_status.connect(status)
    probe.start()
    QTimer.singleShot(900_000, lambda: finish("timed out", None))
    app.exec()
    w.close()

    def intervals(a: str, b: str) -> list[float]:
        seg = ticks[marks.get(a, 0):marks.get(b, len(ticks))]
        return [(y - x) * 1e3 for x, y in zip(seg[:-1], seg[1:])]

    def lat(ns: list[int]) -> dict:
        if not ns:
            return {"n": 0}
        a = sorted(x / 1e6 for x in ns)
        return {"n": len(a), "p50": statistics.median(a),
                "p99": a[min(len(a) - 1, int(0.99 * len(a)))], "max": a[-1]}

    def busy(a: str, b: str) -> float | None:
        if a not in cpu or b not in cpu:
            return None
        wall = cpu[b][0] - cpu[a][0]
        return (cpu[b][1] - cpu[a][1]) / wall if wall > 0 else None

    job_from = "job_running0" if "job_running0" in marks else "idle1"
    out = {"idle": _stats(intervals("idle0", "idle1")),
           "gui_busy_idle": busy("idle0", "idle1"), "gui_busy_job": busy(job_from, "job1"),
           "job": _stats(intervals(job_from, "job1")),
           "job_s": res.get("job_t1", 0.0) - res.get("job_running_t0", res.get("job_t0", 0.0)),
           "idle_latency": lat(res.get("idle_latency", [])),
           "job_latency": lat(res.get("job_latency", [])), "error": res.get("error")}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="a shorter take and idle window")
    p.add_argument("--json", action="store_true", help="last line: one JSON object")
    p.add_argument("--method", default="imu-naive", help="pose method of the job (default "
                                                         "imu-naive)")
    p.add_argument("--duration", type=float, default=None,
                   help="seconds of synthetic walk after the calibration segment (default 40, "
                        "quick 10)")
    args = p.parse_args(argv)
    duration = args.duration if args.duration is not None else (10.0 if args.quick else 40.0)
    idle_s = 3.0 if args.quick else 8.0
    tmp = Path(tempfile.mkdtemp(prefix="roshi-bench-stall-"))
    session = tmp / "sessions" / "walk"
    session.parent.mkdir(parents=True)
    t = time.perf_counter()
    _cli("synth", "--motion", "walk", "--duration", f"{duration:g}", "--calibration-s", "8",
         "--seed", "1", "--session", str(session))
    _cli("calibrate", str(session))
    print(f"synthetic take {session} ({duration:g} s walk + 8 s calibration) made and "
          f"calibrated in {time.perf_counter() - t:.1f} s")
    rt_dir = tmp / "rt"
    rt_dir.mkdir(mode=0o700)
    engine = subprocess.Popen(_engine_argv(rt_dir), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, env=_env())
    try:
        r = measure(session, rt_dir, tmp, args.method, idle_s)
    finally:
        from roshi_engine.service.client import EngineClient, EngineError
        from roshi_engine.service.messages import Shutdown
        try:
            with EngineClient.connect(rt_dir, timeout=3.0) as c:
                c.request(Shutdown(), timeout=5.0)
        except EngineError:
            pass
        try:
            engine.wait(15)
        except subprocess.TimeoutExpired:
            engine.kill()
    if r.get("error"):
        raise SystemExit(f"studio_stall: {r['error']}")
    idle, job = r["idle"], r["job"]
    print(f"event loop idle (live view streaming): max tick interval {idle['max']:.1f} ms, "
          f"p99 {idle['p99']:.1f} ms over {idle['n']} ticks of {TICK_MS} ms")
    print(f"event loop during the {args.method} process job ({r['job_s']:.1f} s): max tick "
          f"interval {job['max']:.1f} ms, p99 {job['p99']:.1f} ms, {job['over_50ms']} ticks "
          f"over 50 ms; target ≤ {TARGET_STALL_MS:.0f} ms")
    print(f"GUI thread CPU use: {100 * (r['gui_busy_idle'] or 0):.0f} % idle, "
          f"{100 * (r['gui_busy_job'] or 0):.0f} % during the job (the rest of a late tick is "
          f"the OS giving the cores to other processes: engine, job worker, ...)")
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = None
    for name in ("idle_latency", "job_latency"):
        lat = r[name]
        if lat["n"]:
            print(f"live view latency ({name.split('_')[0]}; arrival → painted): p50 "
                  f"{lat['p50']:.1f} ms, p99 {lat['p99']:.1f} ms, max {lat['max']:.1f} ms "
                  f"over {lat['n']} samples")
    figures = {
        "method": args.method, "take_s": duration + 8.0, "tick_ms": TICK_MS,
        "target_stall_ms": TARGET_STALL_MS, "job_s": r["job_s"],
        "idle_tick_max_ms": idle.get("max"), "idle_tick_p99_ms": idle.get("p99"),
        "job_tick_max_ms": job.get("max"), "job_tick_p99_ms": job.get("p99"),
        "job_ticks": job.get("n"), "job_ticks_over_50ms": job.get("over_50ms"),
        "live_latency_idle_p99_ms": r["idle_latency"].get("p99"),
        "live_latency_job_p50_ms": r["job_latency"].get("p50"),
        "live_latency_job_p99_ms": r["job_latency"].get("p99"),
        "gui_thread_busy_idle": r["gui_busy_idle"], "gui_thread_busy_job": r["gui_busy_job"],
        "load_avg_1min": load, "cpu_count": os.cpu_count(),
        "meets_target": job.get("max", 1e9) <= TARGET_STALL_MS,
    }
    if args.json:
        emit_json(figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
