"""What the live CLI commands do (`roshi simulate/record/status/tracker/demo`).

Each function takes the parsed arguments, calls the library, and prints; no logic of its own
beyond wiring and the terminal display.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from roshi_engine.errors import DeviceError, RoshiError


def _stop_on_signals(stop: threading.Event) -> None:
    def handler(signum, frame):  # noqa: ARG001
        stop.set()
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def simulate(args: argparse.Namespace) -> int:
    from roshi_engine.link.simulator import SimConfig, run_simulator
    kwargs = dict(protocol=args.protocol, motion=args.motion, n_trackers=args.trackers,
                  rate_hz=args.rate, seed=args.seed, duration_s=args.duration)
    if args.clean:
        kwargs.update(dropout_prob=0.0, burst_dropouts_per_min=0.0, corrupt_prob_per_byte=0.0)
    if not 1 <= args.trackers <= 64:
        raise RoshiError(f"is {args.trackers}; give 1 to 64", field="--trackers")
    if not 1.0 <= args.rate <= 1000.0:
        raise RoshiError(f"is {args.rate}; give 1 to 1000 Hz", field="--rate")
    stop = threading.Event()
    _stop_on_signals(stop)
    run_simulator(SimConfig(**kwargs), out=lambda s: print(s, flush=True), stop_event=stop,
                  port_dir=args.port_dir)
    return 0


def _open_link(args: argparse.Namespace, on_event=None):
    from roshi_engine.link.profile import load_profile
    from roshi_engine.link.transport import ReconnectingTransport
    profile = load_profile(getattr(args, "profile", None))
    transport = ReconnectingTransport(args.port, profile, on_event=on_event)
    transport.open()
    return profile, transport


def _live_capture(args: argparse.Namespace, recorder_factory=None, *, duration=None,
                  quiet=False, keys=True) -> "CaptureLoop":  # noqa: F821
    """Runs a capture loop with the live table; returns the finished loop."""
    from roshi_engine.capture import CaptureLoop
    from roshi_engine.link.registry import format_status_table
    from roshi_engine.terminal import KeyReader, LiveText

    holder: dict = {}

    def on_event(kind, t_ns, info):
        loop = holder.get("loop")
        if loop is not None:
            loop.on_link_event(kind, t_ns, info)
        live.note(f"[{_dt.datetime.now():%H:%M:%S}] link {kind}: "
                  + ", ".join(f"{k}={v}" for k, v in info.items()))

    live = LiveText()
    profile, transport = _open_link(args, on_event)
    recorder = recorder_factory(profile, transport.port) if recorder_factory else None
    loop = CaptureLoop(transport, profile, protocol=args.protocol, recorder=recorder,
                       on_protocol=lambda p: live.note(f"protocol: {p}"))
    holder["loop"] = loop
    stop = threading.Event()
    _stop_on_signals(stop)
    started = time.monotonic()

    def on_key(ch: str, rest: str) -> None:
        if ch in "mM" and recorder is not None:
            label = rest or f"marker {len(recorder_markers) + 1}"
            loop.marker(label)
            recorder_markers.append(label)
            live.note(f"marker: {label}")
        elif ch in "qQ":
            stop.set()

    recorder_markers: list[str] = []
    key_reader = KeyReader(on_key).start() if keys else None

    def on_second(lp: CaptureLoop) -> None:
        if quiet:
            return
        elapsed = time.monotonic() - started
        head = f"elapsed {elapsed:6.1f} s   samples {lp.samples_total}"
        if recorder is not None:
            head += f"   recording → {recorder.path}   (m: marker, q/Ctrl-C: stop)"
        live.show(head + "\n" + format_status_table(lp.registry.snapshot(),
                                                    lp.registry.summary_line()))

    try:
        loop.run(stop, duration_s=duration, on_second=on_second)
    finally:
        if key_reader is not None:
            key_reader.stop()
        try:
            loop.close()
        finally:
            transport.close()
    print(format_status_table(loop.registry.snapshot(), loop.registry.summary_line()))
    return loop


def record(args: argparse.Namespace) -> int:
    from roshi_engine.session.info import format_info, session_info
    from roshi_engine.session.recorder import SessionRecorder

    subject = {"name": args.subject, "id": args.subject_id, "height_m": args.height}

    def factory(profile, port):
        return SessionRecorder.create(args.session, profile=profile, protocol=args.protocol,
                                      port=port, timestamps={"method": "pending"},
                                      subject=subject, notes=args.notes)

    _live_capture(args, factory, duration=args.duration, quiet=args.quiet)
    print(format_info(session_info(args.session)))
    return 0


def status(args: argparse.Namespace) -> int:
    duration = 3.0 if args.once else args.duration
    _live_capture(args, None, duration=duration, quiet=args.once, keys=False)
    return 0


def _tracker_id(spec: str, profile) -> int:
    if spec.isdigit():
        return int(spec)
    try:
        return profile.tracker_id(spec)
    except KeyError:
        raise RoshiError(f"'{spec}' is neither a tracker id nor a segment of profile "
                         f"{profile.name}", field="ID") from None




def tracker(args: argparse.Namespace) -> int:
    from roshi_engine.link import binary_protocol as bp
    from roshi_engine.link.profile import load_profile
    from roshi_engine.link.transport import SerialTransport, resolve_port

    profile = load_profile(args.profile)
    port = resolve_port(args.port, profile)
    token = int.from_bytes(os.urandom(4), "little")
    if args.tracker_command == "ping":
        frame, what = bp.encode_ping(token), "ping"
    else:
        tid = _tracker_id(args.tracker, profile)
        what = f"{args.tracker_command} tracker {tid} ({profile.segment(tid)})"
        if args.tracker_command == "identify":
            frame = bp.encode_identify(token, tid, args.duration_ms)
        elif args.tracker_command == "reset":
            frame = bp.encode_reset(token, tid)
        else:
            frame = bp.encode_set_rate(token, tid, args.rate)
    link = SerialTransport(port, profile.baudrate)
    link.open()
    try:
        decoder = bp.BinaryDecoder()
        t_sent = time.monotonic()
        link.write(frame)
        while time.monotonic() - t_sent < 2.0:
            data, t_ns = link.read(0.05)
            for reply in decoder.feed(data, t_ns).replies if data else ():
                if reply.token != token:
                    continue
                rtt_ms = (time.monotonic() - t_sent) * 1e3
                if reply.status != 0:
                    raise DeviceError(f"dongle refused {what}: status {reply.status} "
                                      f"({bp.REPLY_TEXT.get(reply.status, 'unknown')})",
                                      path=port)
                print(f"{what}: ok ({rtt_ms:.1f} ms round trip)")
                return 0
    finally:
        link.close()
    raise DeviceError(f"no reply to {what} within 2 s", path=port,
                      hint="is this a roshi binary-protocol dongle? the RoSHI reference "
                           "(ASCII) dongle takes no commands")


def demo(args: argparse.Namespace) -> int:
    """Virtual suit in its own process → record `--duration` s → status table → summary."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    session = out / f"demo-{_dt.datetime.now():%Y%m%d-%H%M%S}"
    from roshi_engine.service.frozen import frozen_cli_command
    sim_args = ["simulate", "--protocol", args.protocol, "--motion", args.motion]
    sim = subprocess.Popen(
        frozen_cli_command(sim_args) or [sys.executable, "-m", "roshi_engine.cli", *sim_args],
        stdout=subprocess.PIPE, text=True)
    try:
        assert sim.stdout is not None
        first = sim.stdout.readline().strip()
        if not first.startswith("port: "):
            raise RoshiError(f"the virtual suit did not start (said: {first!r})")
        port = first.split(": ", 1)[1]
        threading.Thread(target=lambda: [None for _ in sim.stdout], daemon=True).start()
        print(f"virtual suit ({args.protocol} protocol, {args.motion} motion) streaming on {port}")
        print(f"recording {args.duration:.0f} s into {session} ...")
        ns = argparse.Namespace(port=port, protocol="auto", profile=None, session=str(session),
                                duration=args.duration, subject="demo", subject_id="",
                                height=1.75, notes="make demo: simulated suit", quiet=False)
        record(ns)
    finally:
        sim.terminate()
        try:
            sim.wait(5)
        except subprocess.TimeoutExpired:
            sim.kill()
    print(f"\nsession folder: {session}")
    synth = None
    if not getattr(args, "no_pipeline", False):
        synth = demo_pipeline(out / f"{session.name}-pipeline", motion=args.motion)
    print(f"\nnext: roshi info {session} --json\n"
          f"      roshi studio --sessions-root {out}   (the desktop studio: the sessions are "
          f"listed under Sessions; playback, processing and export are there too)")
    if synth is not None:
        print(f"      roshi view {synth}   (the processed take in the rerun viewer)")
    print(f"\nopen the studio on the demo session: roshi studio --session {synth or session}")
    return 0


def _demo_method() -> str:
    """`roshi` when the shipped motion prior is installed, else the prior-free `roshi-opt`."""
    from roshi_engine.pose.prior.checkpoint import SHIPPED_PRIOR_DIR
    return "roshi" if (SHIPPED_PRIOR_DIR / "prior.safetensors").is_file() else "roshi-opt"


def demo_pipeline(session: Path, *, motion: str = "mixed", duration_s: float = 30.0) -> Path:
    """The processing half of `make demo`, with no external data: a synthetic take of the
    simulator's procedural motion (suit, glasses, calibration video) → calibrate → process →
    export npz → score against the ground truth. Returns the session folder."""
    from roshi_engine.cli import main as cli
    method = _demo_method()
    steps = [
        ("synthesising a take (procedural motion, suit + glasses + calibration segment)",
         ["synth", "--motion", motion, "--duration", f"{duration_s:g}", "--session", str(session)]),
        ("calibrating", ["calibrate", str(session)]),
        (f"processing with --method {method}", ["process", str(session), "--method", method]),
        ("exporting", ["export", str(session), "--format", "npz", "--out",
                       str(session / "exports" / f"{method}.npz")]),
    ]
    for title, argv in steps:
        print(f"\n== {title}: roshi {' '.join(argv)}", flush=True)
        rc = cli(argv)
        if rc != 0:
            raise RoshiError(f"demo step 'roshi {argv[0]}' failed (exit {rc})")
    from roshi_engine.evaluation.harness import score_prediction
    from roshi_engine.evaluation.synth import read_gt
    from roshi_engine.export.npz import read_export_npz
    report, _ = score_prediction(read_gt(session / "gt.npz"),
                                 read_export_npz(session / "exports" / f"{method}.npz"))
    print(f"\n{method} against the synthetic ground truth: MPJPE {report.mpjpe_cm:.1f} cm, "
          f"JAE {report.jae_deg:.1f} deg (foot skating {report.foot_skating_cm_per_s:.1f} cm/s)"
          if hasattr(report, "foot_skating_cm_per_s") else
          f"\n{method} against the synthetic ground truth: MPJPE {report.mpjpe_cm:.1f} cm, "
          f"JAE {report.jae_deg:.1f} deg")
    return session


def import_data(args: argparse.Namespace) -> int:
    """`roshi import roshi|aria|tum`: one importer call, then its report."""
    if args.import_kind == "roshi":
        from roshi_engine.ingest.roshi_import import (RoshiImportConfig, import_roshi_imu_csv,
                                                      import_roshi_recording)
        from roshi_engine.link.profile import load_profile
        rec = Path(args.recording)
        config = RoshiImportConfig(rate_hz=args.rate_hz)
        profile = load_profile(args.profile)
        bare = rec.suffix.lower() == ".csv" or (rec.is_dir() and not (rec / "imu").is_dir())
        fn = import_roshi_imu_csv if bare else import_roshi_recording
        report = fn(rec, args.session, profile=profile, config=config)
    else:
        from roshi_engine.aria.head import HeadResampleConfig
        try:
            head = HeadResampleConfig(rate_hz=args.rate, max_gap_s=args.max_gap_ms / 1e3)
        except ValueError as e:
            raise RoshiError(str(e), field="--rate/--max-gap-ms") from None
        if args.import_kind == "aria":
            from roshi_engine.ingest.aria_import import AriaImportConfig, import_aria
            report = import_aria(args.inputs, args.session,
                                 config=AriaImportConfig(head=head, trajectory=args.trajectory))
        else:
            from roshi_engine.ingest.tum_import import TumImportConfig, import_tum
            report = import_tum(args.trajectory, args.session, T_camera_cpf=args.T_camera_cpf,
                                time_base=args.time_base, T_world_traj=args.T_world_traj,
                                config=TumImportConfig(head=head))
    for line in report.lines():
        print(line)
    return 0


def _nearest_marker(session: str, at: str) -> dict:
    from roshi_engine.session.edit import effective_markers
    from roshi_engine.session.manifest import read_manifest
    from roshi_engine.session.markers import read_events, resolve_at
    t = resolve_at(at, read_manifest(session)["started_utc_ns"])
    markers = effective_markers(read_events(session))
    if not markers:
        raise RoshiError(f"{session}: the session has no markers", field="marker")
    best = min(markers, key=lambda mk: abs(mk["t_utc_ns"] - t))
    if abs(best["t_utc_ns"] - t) > 100_000_000:
        raise RoshiError(f"{session}: no marker within 0.1 s of {at!r}", field="marker")
    return best


def marker(args: argparse.Namespace) -> int:
    """`roshi marker`: add (--at, --label), edit (--edit T [--label] [--at]) or delete (--delete T)."""
    from roshi_engine.session.edit import edit_marker
    from roshi_engine.session.markers import add_marker
    if args.edit and args.delete:
        raise RoshiError("give --edit or --delete, not both", field="--edit")
    if args.edit or args.delete:
        target = _nearest_marker(args.session, args.edit or args.delete)
        ev = edit_marker(args.session, target_t_utc_ns=target["t_utc_ns"], target_label=target["label"],
                         new_label=args.label, new_at=args.at if args.edit else None,
                         delete=bool(args.delete))
        what = "deleted" if args.delete else "changed"
        print(f"marker '{target['label']}' at {target['t_utc_ns']} ns {what} in {args.session}"
              + (f" (now '{ev.get('new_label', target['label'])}' at "
                 f"{ev.get('new_t_utc_ns', target['t_utc_ns'])} ns)" if not args.delete else ""))
        return 0
    if args.at is None or args.label is None:
        raise RoshiError("adding a marker needs --at and --label", field="--at")
    m = add_marker(args.session, args.at, args.label)
    print(f"marker '{m['label']}' at {m['t_utc_ns']} ns added to {args.session}")
    return 0


def trim_or_split(args: argparse.Namespace) -> int:
    """`roshi trim` / `roshi split` (session.edit)."""
    from roshi_engine.session.edit import split_session, trim_session
    from roshi_engine.session.manifest import read_manifest
    from roshi_engine.session.markers import resolve_at
    man = read_manifest(args.session)
    start = man["started_utc_ns"]
    if args.command == "trim":
        a = resolve_at(args.from_t, start)
        b = resolve_at(args.to_t, start) if args.to_t is not None else (man["stopped_utc_ns"] or start)
        out = trim_session(args.session, args.out, a, b)
        print(f"{out}: {(min(b, man['stopped_utc_ns'] or b) - max(a, start)) / 1e9:.2f} s of {args.session}")
        return 0
    at = None if args.at is None else [resolve_at(t, start) for t in args.at]
    parts = split_session(args.session, args.out_root, at)
    for p in parts:
        m = read_manifest(p)
        print(f"{p}: {(m['stopped_utc_ns'] - m['started_utc_ns']) / 1e9:.2f} s")
    return 0
