"""Pose accuracy of every method on the Bandai Namco benchmark, laid out as the paper's Table III.

    python bench/pose_accuracy.py [--quick] [--json] [--methods LIST] [--noise-scales 0.5,1,2]
                                  [--mocap-root DIR] [--work DIR] [--out DIR] [--device cpu|cuda]

Each clip of the split (`roshi_engine.evaluation.dataset`: --quick the 8-clip "dev-mini", else
the 115-clip "dev") is synthesised into a RoSHI session (`evaluation.synth`: suit, calibration
video, Aria trajectory, with the synth's default noise times each noise scale), calibrated,
processed by each method, exported at the mocap rate and scored against the mocap
(`evaluation.harness`; frames of the calibration segment are not scored). Printed: Table III
(rows methods, one column per noise scale, "MPJPE cm / JAE deg"), the detailed metrics per
column and, with more than one noise scale, how MPJPE / JAE change relative to scale 1 (or the
first scale). Methods that are not available or fail are listed as such. Synthesised sessions
are cached in --work (default: a temporary folder, removed at the end); --out keeps the tables,
CSV, JSON and the per-take plots. With --json the last line is one JSON object of the figures:
`<method>.mpjpe_cm@<scale>`, `<method>.jae_deg@<scale>`, `<method>.pa_mpjpe_cm@<scale>`,
`<method>.status@<scale>`, frames, clips, wall time.

Default data: ../shared/data/motion/bandai-namco beside the checkout (the benchmark machine's
copy); pass --mocap-root elsewhere.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from _common import REPO, emit_json  # noqa: E402  (sets sys.path)

from roshi_engine.evaluation.harness import (DEFAULT_METHODS, EvalConfig, EvalReport,  # noqa: E402
                                             parse_methods, run_evaluation)
from roshi_engine.evaluation.report import (details_markdown, table_iii_markdown,  # noqa: E402
                                            write_report)

DEFAULT_ROOT = REPO.parent / "shared" / "data" / "motion" / "bandai-namco"


def _label(split: str, scale: float) -> str:
    return f"{split} x{scale:g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="dev-mini (8 clips) instead of dev")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--methods", default=",".join(DEFAULT_METHODS))
    ap.add_argument("--noise-scales", default=None,
                    help="comma-separated noise multipliers (default: 1 with --quick, "
                         "else 0.5,1,2)")
    ap.add_argument("--mocap-root", default=str(DEFAULT_ROOT))
    ap.add_argument("--work", default=None, help="cache of synthesised sessions")
    ap.add_argument("--out", default=None, help="keep tables, CSV, JSON and plots here")
    ap.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    ap.add_argument("--max-duration", type=float, default=None,
                    help="synthesise at most this many seconds of each clip")
    args = ap.parse_args()

    import torch
    torch.set_num_threads(max(1, min(4, torch.get_num_threads())))
    split = "dev-mini" if args.quick else "dev"
    scales = [float(s) for s in (args.noise_scales or ("1" if args.quick else "0.5,1,2"))
              .split(",") if s.strip()]
    methods = parse_methods(args.methods)
    tmp = None
    work = args.work
    if work is None:
        tmp = tempfile.TemporaryDirectory(prefix="roshi-pose-accuracy-")
        work = tmp.name
    t0 = time.perf_counter()
    try:
        datasets = []
        for scale in scales:
            cfg = EvalConfig(methods=methods, work_dir=str(Path(work)), mocap_root=args.mocap_root,
                             noise_scale=scale, device=args.device, plots=False,
                             max_duration_s=args.max_duration)
            rep = run_evaluation([f"bandai-namco:{split}"], cfg,
                                 progress=lambda line: print(line, flush=True))
            d = rep.datasets[0]
            datasets.append(type(d)(_label(split, scale), d.takes, d.methods, d.notes))
        full = EvalReport(tuple(datasets), methods, EvalConfig(methods=methods))
        if args.out is not None:
            files = write_report(full, args.out, plots=True)
            print(f"written: {', '.join(files.values())}")
    finally:
        if tmp is not None:
            tmp.cleanup()
    wall = time.perf_counter() - t0

    print()
    print(f"Table III on bandai-namco:{split} (MPJPE cm / JAE deg; columns: noise scale)")
    print(table_iii_markdown(full))
    print(details_markdown(full))
    figures: dict[str, object] = {"split": split, "noise_scales": scales, "wall_s": round(wall, 1),
                                  "clips": len({t.take for t in datasets[0].takes})}
    for d, scale in zip(datasets, scales):
        for m in methods:
            s = d.summary(m)
            figures[f"{m}.status@{scale:g}"] = s["status"]
            for k in ("mpjpe_cm", "jae_deg", "pa_mpjpe_cm", "root_trajectory_error_cm"):
                v = s.get(k)
                figures[f"{m}.{k}@{scale:g}"] = (round(float(v), 3)
                                                 if v is not None and v == v else None)
            figures[f"{m}.frames@{scale:g}"] = s["frames"]
    if len(scales) > 1:
        ref = 1.0 if 1.0 in scales else scales[0]
        print(f"Change with the noise scale (relative to x{ref:g}):")
        print("| method | " + " | ".join(f"x{s:g}" for s in scales) + " |")
        print("|---|" + "---|" * len(scales))
        for m in methods:
            base_mp = figures.get(f"{m}.mpjpe_cm@{ref:g}")
            base_ja = figures.get(f"{m}.jae_deg@{ref:g}")
            cells = []
            for s in scales:
                mp, ja = figures.get(f"{m}.mpjpe_cm@{s:g}"), figures.get(f"{m}.jae_deg@{s:g}")
                if mp is None or ja is None or base_mp is None or base_ja is None:
                    cells.append("-")
                else:
                    cells.append(f"{mp:.1f} ({mp - base_mp:+.1f}) / {ja:.1f} ({ja - base_ja:+.1f})")
            print(f"| {m} | " + " | ".join(cells) + " |")
        print()
    print(f"wall time {wall:.0f} s")
    if args.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
