"""The `roshi` command. Thin: parse arguments, call one library function, print the result.

User-caused errors (`RoshiError`) print as one line on stderr and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from roshi_engine.errors import RoshiError


def _add_link_args(p: argparse.ArgumentParser, *, port_required: bool = False) -> None:
    p.add_argument("--port", required=port_required, default=None,
                   help="serial port of the dongle (default: auto-detect by USB id); "
                        "also pty paths and pyserial URLs such as loop://")
    p.add_argument("--protocol", choices=("auto", "ascii", "binary"), default="auto",
                   help="link protocol (default: detect from the first bytes)")
    p.add_argument("--profile", default=None, metavar="FILE",
                   help="hardware profile TOML (default: the built-in RoSHI reference suit)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="roshi", description=__doc__.splitlines()[0])
    from roshi_engine import __version__
    parser.add_argument("--version", action="version", version=f"roshi {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("simulate", help="stream a virtual suit over a pseudo-terminal")
    p.add_argument("--protocol", choices=("ascii", "binary"), default="binary")
    p.add_argument("--motion", choices=("walk", "squat", "wave", "mixed"), default="mixed")
    p.add_argument("--trackers", type=int, default=9, help="number of trackers (ids 1..N)")
    p.add_argument("--rate", type=float, default=100.0, help="per-tracker rate (Hz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    p.add_argument("--port-dir", default=None, help="folder for the stable port symlink")
    p.add_argument("--clean", action="store_true",
                   help="no faults: no dropouts, no corrupted bytes")

    p = sub.add_parser("record", help="record a session from the dongle (Ctrl-C stops)")
    _add_link_args(p)
    p.add_argument("--session", required=True, metavar="DIR", help="new session folder")
    p.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    p.add_argument("--subject", default="", help="subject name")
    p.add_argument("--subject-id", default="", help="subject id")
    p.add_argument("--height", type=float, default=None, help="subject height (m)")
    p.add_argument("--notes", default="")
    p.add_argument("--quiet", action="store_true", help="no live status table")

    p = sub.add_parser("status", help="show the live tracker table without recording")
    _add_link_args(p)
    p.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    p.add_argument("--once", action="store_true", help="listen 3 s, print one table, exit")

    p = sub.add_parser("info", help="summary of a session")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--json", action="store_true", help="one JSON object (keys: docs/formats.md)")

    p = sub.add_parser("marker", help="add, rename, move or delete a marker of a recorded session")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--at", help="seconds from the take start, or an ISO-8601 UTC time: where to add "
                   "the marker (or, with --edit, its new time)")
    p.add_argument("--label", help="the marker's text (with --edit: its new text)")
    p.add_argument("--edit", metavar="T", help="change the marker nearest to T (within 0.1 s)")
    p.add_argument("--delete", metavar="T", help="delete the marker nearest to T (within 0.1 s)")

    p = sub.add_parser("trim", help="write the part of a take between two times as a new session")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--from", dest="from_t", default="0", help="start: seconds from the take start "
                   "or ISO-8601 UTC (default: the start)")
    p.add_argument("--to", dest="to_t", default=None, help="end (default: the end of the take)")
    p.add_argument("--out", required=True, help="the new session folder")

    p = sub.add_parser("split", help="split a take at its markers (or given times) into new sessions")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--out-root", required=True, help="folder for the parts (<name>_partNN)")
    p.add_argument("--at", action="append", default=None,
                   help="split time (seconds from the start or ISO UTC); repeat; default: the markers")

    p = sub.add_parser("tracker", help="commands to one tracker through the dongle")
    tsub = p.add_subparsers(dest="tracker_command", required=True, metavar="ACTION")
    for name, helptext in (("identify", "blink the tracker's LED"),
                           ("reset", "restart the tracker's IMU fusion"),
                           ("set-rate", "set the tracker's sample rate")):
        tp = tsub.add_parser(name, help=helptext)
        tp.add_argument("tracker", metavar="ID", help="tracker id or segment name")
        if name == "set-rate":
            tp.add_argument("rate", type=int, metavar="HZ")
        if name == "identify":
            tp.add_argument("--duration-ms", type=int, default=2000)
        tp.add_argument("--port", default=None)
        tp.add_argument("--profile", default=None, metavar="FILE")
    tp = tsub.add_parser("ping", help="round trip to the dongle")
    tp.add_argument("--port", default=None)
    tp.add_argument("--profile", default=None, metavar="FILE")

    p = sub.add_parser("profile", help="print a hardware profile (default: built-in)")
    p.add_argument("file", nargs="?", default=None)

    p = sub.add_parser("import", help="bring Aria, TUM, RoSHI reference or body-estimator data "
                                          "into a session")
    isub = p.add_subparsers(dest="import_kind", required=True, metavar="KIND")
    ip = isub.add_parser("roshi", help="a RoSHI reference recording (or a bare imu_data.csv) "
                                       "→ a new session")
    ip.add_argument("recording", metavar="RECORDING",
                    help="recording folder, a folder holding imu_data.csv, or the CSV itself")
    ip.add_argument("--session", required=True, metavar="DIR", help="new session folder")
    ip.add_argument("--profile", default=None, metavar="FILE")
    ip.add_argument("--rate-hz", type=float, default=None,
                    help="nominal tracker rate for de-batching (default: the profile's)")
    ip = isub.add_parser("aria", help="attach Aria VRS / MPS outputs to a session (by UTC)")
    ip.add_argument("inputs", nargs="+", metavar="VRS|MPS_FOLDER")
    ip.add_argument("--session", required=True, metavar="DIR")
    ip.add_argument("--rate", type=float, default=30.0, help="head trajectory rate (Hz)")
    ip.add_argument("--max-gap-ms", type=float, default=50.0,
                    help="no interpolation across source gaps longer than this")
    ip.add_argument("--trajectory", choices=("auto", "closed_loop", "open_loop"), default="auto")
    ip = isub.add_parser("body", help="a body-estimator output (smpl_parameters.npz or a folder of "
                                      "<frame>_smpl.npz) → an existing session's roshi_reference "
                                      "import")
    ip.add_argument("file", metavar="FILE", help="smpl_parameters.npz or a per-frame folder")
    ip.add_argument("--session", required=True, metavar="DIR", help="existing session folder")
    tg = ip.add_mutually_exclusive_group(required=True)
    tg.add_argument("--metadata", default=None, metavar="FILE",
                    help="RoSHI metadata.json: frame times by frameIndex")
    tg.add_argument("--t0", default=None, metavar="ISO",
                    help="UTC time of frame index 0 (ISO-8601; needs --fps)")
    ip.add_argument("--fps", type=float, default=None, help="frame rate with --t0")
    ip = isub.add_parser("tum", help="attach a TUM-format trajectory from another SLAM system")
    ip.add_argument("trajectory", metavar="TRAJ", help="lines: t tx ty tz qx qy qz qw")
    ip.add_argument("--session", required=True, metavar="DIR")
    ip.add_argument("--T-camera-cpf", required=True, dest="T_camera_cpf", metavar="T",
                    help="camera→CPF transform: 'qw,qx,qy,qz,tx,ty,tz' or a JSON/4x4 text file")
    ip.add_argument("--time-base", required=True,
                    help="utc-s | utc-ns | offset:<UTC ISO start> (docs/ingest.md)")
    ip.add_argument("--T-world-traj", dest="T_world_traj", default=None, metavar="T",
                    help="rotate/translate the trajectory's world into roshi's Z-up world")
    ip.add_argument("--rate", type=float, default=30.0, help="head trajectory rate (Hz)")
    ip.add_argument("--max-gap-ms", type=float, default=50.0)
    _add_optitrack_parser(isub)

    p = sub.add_parser("calibrate", help="calibrate a session's trackers (stored as a new "
                                         "calibration version)")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--method", choices=("vision", "pose", "motion"), default=None,
                   help="default: vision when the session has tag detections and body "
                        "rotations; otherwise it says which method the data allows")
    p.add_argument("--from", dest="from_t", metavar="T", default=None,
                   help="use data from T on and apply the new version from T: seconds from the "
                        "take start (12.5) or an ISO-8601 UTC time")
    p.add_argument("--export-json", dest="export_json", metavar="FILE", default=None,
                   help="also write imu_calibration.json in the RoSHI reference layout")

    p = sub.add_parser("check-calibration", help="run the drift/slip monitor over a session "
                                                 "(writes calibration/monitor.json)")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--window", type=float, default=10.0, metavar="S", help="window length (s)")
    p.add_argument("--no-head", dest="head", action="store_false",
                   help="ignore the imported head trajectory (no pelvis heading check)")

    p = sub.add_parser("detect-tags", help="detect AprilTags in a calibration video into a "
                                           "session (for roshi calibrate)")
    p.add_argument("session", help="session folder to add the detections to")
    p.add_argument("video", help="calibration video file (.mp4, .mov, .avi, ...)")
    p.add_argument("--intrinsics", metavar="FILE", default=None,
                   help="JSON with K or fx,fy,cx,cy, or the RoSHI app's metadata.json "
                        "(default: the session's imported camera.json)")
    p.add_argument("--t0", metavar="ISO", default=None,
                   help="UTC time of frame 0 (ISO-8601 or ns) when no metadata.json gives "
                        "frame times")
    p.add_argument("--fps", metavar="N", type=float, default=None,
                   help="frame rate (default: the video's)")

    p = sub.add_parser("sync", help="measure clock offsets (IMU↔Aria, phone↔PC) and the "
                                    "residual sync error of a session")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--apply", action="store_true",
                   help="record confident offsets in the manifest for later stages")
    p.add_argument("--max-offset", type=float, default=1.0, metavar="S",
                   help="largest offset searched (s)")
    p.add_argument("--min-confidence", type=float, default=0.3)

    p = sub.add_parser("engine", help="run the capture engine process that the studio talks to")
    p.add_argument("--runtime-dir", default=None, metavar="DIR",
                   help="folder for engine.json and the socket (default: $ROSHI_RUNTIME_DIR, "
                        "$XDG_RUNTIME_DIR/roshi or /tmp/roshi-<uid>)")
    p.add_argument("--background", action="store_true",
                   help="start a detached engine (unless one answers) and return")

    p = sub.add_parser("studio", add_help=False,
                       help="the desktop studio (starts or attaches to the engine); "
                            "`roshi studio --help` lists its options")

    p = sub.add_parser("view", help="open a session in the Rerun viewer "
                       "(writes <session>/viz/session.rrd)")
    p.add_argument("session", help="session folder")
    p.add_argument("--rrd", metavar="OUT", default=None,
                   help="where to write the .rrd (default: <session>/viz/session.rrd)")
    p.add_argument("--no-viewer", dest="viewer", action="store_false",
                   help="only write the .rrd; do not start the viewer")

    p = sub.add_parser("phone-link", help="receive start/stop and uploads from the RoSHI "
                                          "calibration iPhone app")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for uploads (<out>/<session>/<name>) and phone_link_events.jsonl")
    p.add_argument("--port", type=int, default=50000,
                   help="TCP port the app connects to (default 50000)")
    p.add_argument("--no-zeroconf", action="store_true", help="do not advertise _roshi._tcp.local.")

    p = sub.add_parser("tags", help="printable sheet of the suit's AprilTags at exact size (PDF)")
    p.add_argument("--out", required=True, metavar="FILE", help="PDF to write, e.g. sheet.pdf")
    p.add_argument("--paper", type=str.lower, choices=("a4", "letter"), default="a4")
    p.add_argument("--ids", default="0-8", metavar="IDS",
                   help="tag ids, e.g. 0-8 or 0,2,5 (tag k is worn by tracker k+1)")
    p.add_argument("--profile", default=None, metavar="FILE",
                   help="hardware profile TOML (default: the built-in RoSHI reference suit)")

    _add_eval_parser(sub)
    p = sub.add_parser("synth", help="synthetic session with ground truth (gt.npz) from mocap "
                                     "(BVH) or procedural motion")
    p.add_argument("mocap", nargs="?", default=None, metavar="MOCAP", help="a .bvh clip")
    p.add_argument("--motion", choices=("walk", "squat", "wave", "mixed"), default=None,
                   help="procedural motion instead of a mocap file")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="seconds of motion after the calibration segment (procedural default "
                        "20; mocap: at most this much of the clip)")
    p.add_argument("--layout", choices=("session", "roshi"), default="session",
                   help="session (default, needs --session) or a RoSHI reference recording "
                        "folder (needs --out)")
    p.add_argument("--session", default=None, metavar="DIR", help="new session folder")
    p.add_argument("--out", default=None, metavar="DIR", help="new recording folder (--layout "
                                                               "roshi)")
    p.add_argument("--vrs", default=None, metavar="FILE",
                   help="copy this Aria .vrs (its T_device_cpf is used) instead of writing "
                        "device_calibration.json")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--noise-scale", type=float, default=None, metavar="X",
                   help="multiply every noise level (0: a clean take; default 1)")
    p.add_argument("--imu-noise-deg", type=float, default=None, metavar="DEG")
    p.add_argument("--drift-deg-per-min", type=float, default=None, metavar="DEG")
    p.add_argument("--slam-noise-cm", type=float, default=None, metavar="CM")
    p.add_argument("--calibration-s", type=float, default=None, metavar="S",
                   help="length of the calibration segment (default 20)")
    p.add_argument("--height", type=float, default=None, metavar="M",
                   help="body height for procedural motion (default 1.75)")
    p.add_argument("--json", action="store_true", help="one JSON object")

    p = sub.add_parser("demo", help="virtual suit → 20 s recorded session; then a synthetic take → "
                       "calibrate → process → export, scored against its ground truth")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--protocol", choices=("ascii", "binary"), default="binary")
    p.add_argument("--motion", choices=("walk", "squat", "wave", "mixed"), default="mixed")
    p.add_argument("--out", default="sessions", help="folder for the demo session")
    p.add_argument("--no-pipeline", action="store_true",
                   help="only the recording (skip synth → calibrate → process → export)")
    _add_prior_parser(sub)
    _add_pose_parsers(sub)
    _add_retarget_parser(sub)
    return parser


def _add_retarget_parser(sub) -> None:
    """`roshi retarget` (docs/retarget.md)."""
    p = sub.add_parser("retarget", help="retarget a session's body motion to a robot (MuJoCo + "
                                        "mink IK): tracker CSV, motion npz, readiness report")
    p.add_argument("session", metavar="SESSION",
                   help="session folder with a pose result (or an npz export)")
    p.add_argument("--robot", default="unitree_g1", help="robot (default unitree_g1)")
    p.add_argument("--out", required=True, metavar="PATH",
                   help="output CSV (beside it: PATH stem .npz and .report.json)")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (Hz, default 30)")
    p.add_argument("--robot-model", default=None, metavar="PATH",
                   help="robot MJCF file or folder (default: $MENAGERIE_ROOT/<robot>, else the "
                        "mujoco_menagerie package)")
    p.add_argument("--method", default=None, help="pose result to use (default: most recent)")
    p.add_argument("--iterations", type=int, default=None, metavar="N",
                   help="IK steps per frame (default 2)")
    p.add_argument("--json", action="store_true", help="print the readiness report as JSON")


def _add_prior_parser(sub) -> None:
    """`roshi prior train|info` (the motion prior, docs/prior.md)."""
    p = sub.add_parser("prior", help="train or inspect the motion prior (docs/prior.md)")
    psub = p.add_subparsers(dest="prior_command", required=True, metavar="ACTION")
    tp = psub.add_parser("train", help="train a prior on BVH mocap (prints step, loss, it/s, ETA)")
    tp.add_argument("--bvh", nargs="+", required=True, metavar="DIR",
                    help="folders (searched recursively) or files of BVH clips (30 fps)")
    tp.add_argument("--out", required=True, metavar="PRIOR",
                    help="output folder: prior.safetensors + prior.json + training state")
    tp.add_argument("--config", choices=("small", "egoallo"), default="small")
    tp.add_argument("--steps", type=int, default=None, help="planned steps (default 3000)")
    tp.add_argument("--minutes", type=float, default=None,
                    help="stop (with a checkpoint) after this many minutes")
    tp.add_argument("--resume", action="store_true", help="continue the run in --out exactly")
    tp.add_argument("--split", default=None, metavar="FILE",
                    help='JSON {"train": [...], "dev": [...], "test": [...]}; trains on "train" '
                         "(default: the Bandai Namco benchmark split's train clips)")
    tp.add_argument("--include", action="append", default=[], metavar="GLOB",
                    help="only clips matching this glob (repeatable)")
    tp.add_argument("--exclude", action="append", default=[], metavar="GLOB",
                    help="leave out clips matching this glob (repeatable)")
    tp.add_argument("--exclude-style", action="append", default=[], metavar="STYLE",
                    help="leave out a Bandai Namco style, e.g. old (repeatable)")
    tp.add_argument("--batch-size", type=int, default=None, help="windows per step (default 32)")
    tp.add_argument("--lr", type=float, default=None, help="peak learning rate (default 5e-4)")
    tp.add_argument("--checkpoint-every", type=int, default=None, help="steps (default 250)")
    tp.add_argument("--seed", type=int, default=None)
    tp.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    tp.add_argument("--cache", default=None, metavar="FILE",
                    help="preprocessed-data cache (.npz; default <out>/train_data.npz)")
    tp.add_argument("--json", action="store_true", help="print a JSON summary as the last line")
    ip = psub.add_parser("info", help="summary of a prior (roshi or EgoAllo checkpoint)")
    ip.add_argument("path", nargs="?", default=None, metavar="PATH",
                    help="prior folder (default: the shipped prior)")
    ip.add_argument("--json", action="store_true")


def _prior_command(args: argparse.Namespace) -> int:
    if args.prior_command == "info":
        from roshi_engine.pose.prior.checkpoint import prior_info
        info = prior_info(args.path)
        if args.json:
            print(json.dumps(info))
        else:
            c = info["config"]
            print(f"{info['kind']} prior {info['path']}")
            print(f"  config {c['name']}: d={c['d_latent']} ffn={c['d_feedforward']} "
                  f"heads={c['num_heads']} layers={c['encoder_layers']}+{c['decoder_layers']} "
                  f"hands={c['include_hands']}; {info['num_parameters'] / 1e6:.2f} M parameters")
            print(f"  sha256 {info['sha256']}; skeleton {info['skeleton_kind']}")
            for k in ("name", "training_data", "license", "steps", "final_loss"):
                if k in info["card"]:
                    print(f"  {k}: {info['card'][k]}")
        return 0
    from dataclasses import replace

    from roshi_engine.pose.prior.train import TrainConfig, train_prior
    tc = TrainConfig()
    changes = {k: v for k, v in (("steps", args.steps), ("batch_size", args.batch_size),
                                 ("learning_rate", args.lr),
                                 ("checkpoint_every", args.checkpoint_every),
                                 ("seed", args.seed)) if v is not None}
    summary = train_prior(args.bvh, args.out, config=args.config, train=replace(tc, **changes),
                          minutes=args.minutes, resume=args.resume, split_file=args.split,
                          include=args.include, exclude=args.exclude,
                          exclude_styles=args.exclude_style, cache=args.cache,
                          threads=args.threads, log=lambda s: print(s, flush=True))
    print("\n".join(summary.lines()))
    if args.json:
        from dataclasses import asdict
        print(json.dumps(asdict(summary)))
    return 0


def _add_pose_parsers(sub) -> None:
    """`roshi process` (pose methods over takes) and `roshi export` (docs/pose.md)."""
    from roshi_engine.export import FORMATS
    from roshi_engine.pose.methods import METHOD_NAMES
    p = sub.add_parser("process", help="run a pose method over sessions or folders of sessions")
    p.add_argument("sessions", nargs="+", metavar="SESSION",
                   help="session folders, or folders whose subfolders are sessions")
    p.add_argument("--method", required=True, choices=METHOD_NAMES)
    p.add_argument("--prior", default=None, metavar="PATH",
                   help="motion prior folder (default: the shipped prior)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="method parameter (VALUE parsed as JSON, else a string; repeatable)")
    p.add_argument("--force", action="store_true",
                   help="process again even when inputs and parameters are unchanged")
    p.add_argument("--json", action="store_true", help="print one JSON summary as the last line")
    p = sub.add_parser("export", help="export a session's body motion (npz, amass, bvh, csv, mcap, "
                       "robot-episode)")
    p.add_argument("session", metavar="SESSION")
    p.add_argument("--format", required=True, choices=sorted(FORMATS))
    p.add_argument("--out", default=None, metavar="FILE",
                   help="output file (default: <session>/exports/<method>.<ext>)")
    p.add_argument("--fps", type=float, default=30.0, help="output frame rate (Hz, default 30)")
    p.add_argument("--method", default=None, choices=METHOD_NAMES,
                   help="which result (default: the most recent)")
    # format options (docs/export.md); each applies to the formats named in its help only
    p.add_argument("--robot", default=None, help="robot-episode: retarget result to use "
                   "(default: the only or newest one; '' for none)")
    p.add_argument("--task", default=None, help="robot-episode: task text of the frames before "
                   "the first marker (default 'human motion')")
    p.add_argument("--video", default=None, choices=("auto", "reference", "none"),
                   help="robot-episode: egocentric frames encoded into the episode (auto), "
                   "referenced only, or left out")
    p.add_argument("--blur-faces", action="store_true", default=None,
                   help="robot-episode: blur faces in the encoded egocentric video")
    p.add_argument("--consent", default=None, help="robot-episode: consent statement carried "
                   "into the episode (default: the manifest's extra.consent)")
    p.add_argument("--no-imu", dest="imu", action="store_false", default=None,
                   help="mcap: leave out the tracker samples")
    p.add_argument("--json", action="store_true")


def _add_optitrack_parser(isub) -> None:
    """`roshi import optitrack` (docs/evaluation.md)."""
    ip = isub.add_parser("optitrack", help="an OptiTrack Motive skeleton CSV → the body model "
                                           "fitted to it as the session's ground truth (gt.npz)")
    ip.add_argument("csv", metavar="CSV", help="Motive CSV export of a skeleton (bones)")
    ip.add_argument("--session", required=True, metavar="DIR",
                    help="the take's session folder (gt.npz is written into it)")
    ip.add_argument("--height", type=float, default=None, metavar="M",
                    help="subject height (default: estimated from the mocap bones)")
    ip.add_argument("--skeleton", default=None, help="skeleton asset name (several in the file)")
    ip.add_argument("--units", choices=("auto", "m", "cm", "mm"), default="auto")
    ip.add_argument("--up-axis", choices=("auto", "y", "z"), default="auto")
    ip.add_argument("--timezone", default="local",
                    help="time zone of the capture PC for 'Capture Start Time' (local, UTC, "
                         "+HH:MM or an IANA name; default local)")
    ip.add_argument("--start-utc", default=None, metavar="ISO",
                    help="UTC time of the first frame (replaces Capture Start Time)")
    ip.add_argument("--offset", type=float, default=0.0, metavar="S",
                    help="seconds added to every frame time (a measured clock offset)")
    ip.add_argument("--rate-hz", type=float, default=None,
                    help="keep the frames nearest this rate (default: every frame)")
    ip.add_argument("--calibration-end", default=None, metavar="T",
                    help="frames before T (seconds from the first frame, or ISO-8601 UTC) are "
                         "not scored")
    ip.add_argument("--smplh", default=None, metavar="FILE",
                    help="fit SMPL-H betas (model npz) instead of the default skeleton")
    ip.add_argument("--force", action="store_true", help="replace an existing gt.npz")
    ip.add_argument("--json", action="store_true")


def _add_eval_parser(sub) -> None:
    """`roshi eval` (docs/evaluation.md)."""
    p = sub.add_parser("eval", help="score pose methods against ground truth (Table III)")
    p.add_argument("datasets", nargs="+", metavar="DATASET",
                   help="folder of sessions with gt.npz, one such session, or a split "
                        "(bandai-namco:dev-mini, bandai-namco:dev, ...; needs --mocap-root)")
    p.add_argument("--methods", default="imu-naive,imu-root,roshi-opt,egoallo,roshi",
                   help="comma-separated; 'all' = the five methods; pseudo-methods 'oracle' "
                        "(the ground truth itself) and 'oracle-fk' (its rotations, FK joints)")
    p.add_argument("--out", default="eval", metavar="DIR",
                   help="tables, CSV, JSON, plots (default ./eval)")
    p.add_argument("--work", default=None, metavar="DIR",
                   help="cache of synthesised sessions (default <out>/work)")
    p.add_argument("--mocap-root", default=None, metavar="DIR",
                   help="folder holding the Bandai Namco dataset-1/ and dataset-2/")
    p.add_argument("--noise-scale", type=float, default=1.0,
                   help="noise multiplier of synthesised sessions (default 1)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-duration", type=float, default=None, metavar="S",
                   help="synthesise at most this many seconds of each clip")
    p.add_argument("--calibration-s", type=float, default=None, metavar="S",
                   help="calibration segment of synthesised sessions (default synth's)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    p.add_argument("--prior", default=None, metavar="PATH", help="motion prior folder")
    p.add_argument("--align", choices=("auto", "none", "yaw"), default="auto",
                   help="move predictions onto the ground truth by yaw + translation (auto: "
                        "for real takes in the mocap world)")
    p.add_argument("--force", action="store_true", help="re-run methods already run")
    p.add_argument("--no-plots", dest="plots", action="store_false")
    p.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def _eval_command(args: argparse.Namespace) -> int:
    from roshi_engine.evaluation.harness import EvalConfig, parse_methods, report_json, \
        run_evaluation
    from roshi_engine.evaluation.report import report_lines
    cfg = EvalConfig(methods=parse_methods(args.methods), out_dir=args.out, work_dir=args.work,
                     mocap_root=args.mocap_root, noise_scale=args.noise_scale, seed=args.seed,
                     max_duration_s=args.max_duration, calibration_s=args.calibration_s,
                     device=args.device, prior_path=args.prior, align=args.align,
                     force=args.force, plots=args.plots)
    rep = run_evaluation(args.datasets, cfg,
                         progress=lambda line: print(line, file=sys.stderr, flush=True))
    print("\n".join(report_lines(rep)))
    if args.json:
        print(report_json(rep))
    return 0 if any(t.status == "ok" for t in rep.takes) else 1


def _dispatch(args: argparse.Namespace) -> int:
    from roshi_engine import commands

    if args.command == "simulate":
        return commands.simulate(args)
    if args.command == "record":
        return commands.record(args)
    if args.command == "status":
        return commands.status(args)
    if args.command == "info":
        from roshi_engine.session.info import format_info, session_info
        info = session_info(args.session)
        print(json.dumps(info) if args.json else format_info(info))
        return 0
    if args.command == "marker":
        return commands.marker(args)
    if args.command in ("trim", "split"):
        return commands.trim_or_split(args)
    if args.command == "tracker":
        return commands.tracker(args)
    if args.command == "profile":
        from roshi_engine.link.profile import load_profile
        print(json.dumps(load_profile(args.file).to_dict(), indent=2))
        return 0
    if args.command == "import" and args.import_kind == "body":
        from roshi_engine.calibration.body_import import import_body_estimator
        from roshi_engine.ingest.roshi_reference import utc_iso_to_ns
        if args.t0 is not None and args.fps is None:
            raise RoshiError("--t0 needs --fps", field="--fps")
        report = import_body_estimator(
            args.session, args.file, metadata=args.metadata, fps=args.fps,
            t0_utc_ns=None if args.t0 is None else utc_iso_to_ns(args.t0))
        print("\n".join(report.lines()))
        return 0
    if args.command == "import" and args.import_kind == "optitrack":
        from roshi_engine.evaluation.body_fit import import_optitrack
        res = import_optitrack(args.csv, args.session, height_m=args.height,
                               skeleton=args.skeleton, units=args.units, up_axis=args.up_axis,
                               timezone=args.timezone, start_utc=args.start_utc,
                               offset_s=args.offset, rate_hz=args.rate_hz,
                               calibration_end=args.calibration_end, smplh_path=args.smplh,
                               force=args.force)
        print(json.dumps(res.to_dict()) if args.json else "\n".join(res.lines()))
        return 0
    if args.command == "eval":
        return _eval_command(args)
    if args.command == "import":
        return commands.import_data(args)
    if args.command == "check-calibration":
        from roshi_engine.calibration.session_monitor import check_session_calibration
        report = check_session_calibration(args.session, window_s=args.window, head=args.head)
        print("\n".join(report.lines()))
        return 0 if report.status == "ok" else 1
    if args.command == "calibrate":
        from roshi_engine.calibration.session_calibration import calibrate_session
        out = calibrate_session(args.session, method=args.method, from_t=args.from_t,
                                export_json=args.export_json)
        print("\n".join(out.lines()))
        return 0
    if args.command == "detect-tags":
        from roshi_engine.calibration.video_detections import run_detect_tags
        for line in run_detect_tags(args).lines():
            print(line)
        return 0
    if args.command == "sync":
        from roshi_engine.sync.report import format_sync_summary, sync_session
        result = sync_session(args.session, apply=args.apply, max_offset_s=args.max_offset,
                              min_confidence=args.min_confidence)
        print(format_sync_summary(result))
        return 0
    if args.command == "engine":
        from roshi_engine.service.server import run_engine
        return run_engine(args.runtime_dir, foreground=not args.background)
    if args.command == "view":
        from roshi_engine.viz.rerun_session import view_session
        print(view_session(args.session, args.rrd, viewer=args.viewer))
        return 0
    if args.command == "phone-link":
        from roshi_engine.phone.receiver import run_phone_link
        return run_phone_link(args.out, args.port, not args.no_zeroconf)
    if args.command == "tags":
        from roshi_engine.hardware.tags import parse_tag_ids, write_tag_sheet
        report = write_tag_sheet(args.out, tag_ids=parse_tag_ids(args.ids), profile=args.profile,
                                 paper=args.paper)
        print(report.summary())
        return 0
    if args.command == "synth":
        from roshi_engine.evaluation.synth import SynthConfig, run_synth
        cfg = SynthConfig().with_overrides(
            seed=args.seed, noise_scale=args.noise_scale, imu_noise_deg=args.imu_noise_deg,
            drift_deg_per_min=args.drift_deg_per_min, slam_noise_cm=args.slam_noise_cm,
            calibration_s=args.calibration_s)
        res = run_synth(mocap=args.mocap, motion_kind=args.motion, duration_s=args.duration,
                        layout=args.layout, session=args.session, out=args.out, vrs=args.vrs,
                        height_m=args.height, config=cfg)
        print(json.dumps(res.to_dict()) if args.json else "\n".join(res.lines()))
        return 0
    if args.command == "demo":
        return commands.demo(args)
    if args.command == "prior":
        return _prior_command(args)
    if args.command == "process":
        from roshi_engine.pose.process import run_process_command
        return run_process_command(args.sessions, args.method, prior=args.prior,
                                   device=args.device, seed=args.seed, params=args.param,
                                   force=args.force, json_out=args.json)
    if args.command == "retarget":
        from roshi_engine.export.retarget.ik import RetargetConfig
        from roshi_engine.export.retarget.pipeline import retarget_session
        cfg = RetargetConfig() if args.iterations is None else RetargetConfig(
            iterations=args.iterations)
        outcome = retarget_session(args.session, robot=args.robot, out=args.out, fps=args.fps,
                                   robot_model=args.robot_model, method=args.method, config=cfg)
        if args.json:
            print(json.dumps({**outcome.report,
                              "files": {k: str(v) for k, v in outcome.files.items()}}))
        else:
            print("\n".join(outcome.lines()))
        return 0
    if args.command == "export":
        from roshi_engine.export import export_session
        from roshi_engine.export.formats import FORMAT_OPTIONS, check_format_options
        opts = {k: getattr(args, k) for k in sorted({o for v in FORMAT_OPTIONS.values()
                                                     for o in v})
                if getattr(args, k) is not None}
        check_format_options(args.format, opts)
        path = export_session(args.session, args.format, args.out, fps=args.fps,
                              method=args.method, **opts)
        print(json.dumps({"path": str(path), "format": args.format}) if args.json
              else f"exported {args.session} ({args.format}) -> {path}")
        return 0
    raise AssertionError(args.command)


def _studio(argv: list[str]) -> int:
    """`roshi studio ...`: the studio is its own process (Qt never enters roshi_engine); its
    options (`roshi studio --help`) pass through unchanged."""
    import subprocess

    from roshi_engine.service.frozen import frozen_studio_command
    cmd = frozen_studio_command(argv) or [sys.executable, "-m", "roshi_studio", *argv]
    return subprocess.call(cmd)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["studio"]:
        return _studio(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return _dispatch(args)
    except RoshiError as err:
        print(f"roshi: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
