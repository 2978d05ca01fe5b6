"""Real-time factor and peak memory of the diffusion pose methods ("egoallo", "roshi").

    python bench/pose_speed.py [--quick] [--json] [--threads N] [--prior PATH] [--device D]

A synthetic take (`roshi_engine.pose.synthetic.synthetic_pose_take`: 30 fps, noisy IMU bones and
head, gaps) of 60 s (--quick: 20 s) is processed by each method with its default parameters
(`pose.methods.diffusion.DEFAULT_PARAMS`); the real-time factor is wall time / take duration
(goal for roshi on the 2-core CPU with the small prior: <= 1.0); the process CPU time is printed
too (on a loaded machine, CPU time / threads is the better estimate). --threads: torch's
intra-op threads (the methods' "threads" parameter; default 1, the fastest: with 2 threads on the
shared 2-core machine the many small operations took ~9x the CPU time). The time spent in guidance is
measured separately (the rest is the denoiser and bookkeeping), and EgoAllo's own guidance
schedule (5 iterations after every step, 20 at the end) is timed too. Peak memory: the process's
peak resident set grown while streaming a long take (30 minutes; --quick: 5 minutes) through
roshi with 1 sampling step and 1 guidance iteration (the arrays and per-window work are the same
as a full run; only the number of passes differs), reported per take-minute and extrapolated to
30 minutes. The prior: the shipped one, else `--prior`, else a randomly initialised
`small_config()` model (same cost; the figures say which). With --json the last line is one JSON
object of the figures.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time

import numpy as np
from _common import emit_json  # noqa: E402  (sets sys.path)


def _prior_path(arg: str | None, tmp: str) -> tuple[str | None, str]:
    from roshi_engine.errors import RoshiError
    from roshi_engine.pose.prior.checkpoint import load_prior, save_prior
    if arg:
        return arg, arg
    try:
        load_prior(None)
        return None, "shipped"
    except RoshiError:
        import torch

        from roshi_engine.pose.prior.config import small_config
        from roshi_engine.pose.prior.denoiser import Denoiser
        torch.manual_seed(0)
        cfg = small_config()
        save_prior(Denoiser(cfg), cfg, tmp, {"name": "random small_config (bench)"})
        return tmp, "random small_config"


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads for the methods (their default: 1)")
    ap.add_argument("--prior", default=None)
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    a = ap.parse_args()
    import torch
    torch.set_num_threads(a.threads)   # the methods set it too (their "threads" parameter)

    from roshi_engine.pose.methods import MethodConfig, run_method
    from roshi_engine.pose.methods.diffusion import DEFAULT_PARAMS, EGOALLO_DEFAULTS
    from roshi_engine.pose.prior import guidance as guidance_mod
    from roshi_engine.pose.synthetic import synthetic_pose_take

    spent = {"guidance": 0.0}
    real_guide = guidance_mod.guide_sequence

    def timed_guide(*args, **kwargs):
        t0 = time.perf_counter()
        try:
            return real_guide(*args, **kwargs)
        finally:
            if a.device == "cuda":
                torch.cuda.synchronize()
            spent["guidance"] += time.perf_counter() - t0

    guidance_mod.guide_sequence = timed_guide

    seconds = 20.0 if a.quick else 60.0
    long_minutes = 5.0 if a.quick else 30.0
    figures: dict = {"threads": a.threads, "device": a.device, "take_s": seconds}
    with tempfile.TemporaryDirectory() as tmp:
        prior_path, prior_name = _prior_path(a.prior, tmp)
        figures["prior"] = prior_name
        take = synthetic_pose_take(seconds=seconds, seed=0)
        inputs = take.inputs
        duration = inputs.duration_s
        print(f"take: {seconds:g} s, {len(inputs)} frames at 30 Hz; prior: {prior_name}; "
              f"{a.threads} thread(s), device {a.device}")
        # warm-up (imports, kernels)
        run_method("roshi", synthetic_pose_take(seconds=2.0, seed=1).inputs,
                   MethodConfig(device=a.device, prior_path=prior_path,
                                params={"steps": 2, "threads": a.threads}))
        runs = [("egoallo", {}), ("roshi", {}), ("roshi", dict(EGOALLO_DEFAULTS))]
        for method, schedule in runs:
            params = {**schedule, "threads": a.threads}
            spent["guidance"] = 0.0
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_method(method, inputs, MethodConfig(device=a.device, prior_path=prior_path,
                                                          params=params))
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            g = spent["guidance"]
            v = res.valid
            mpjpe = 100 * float(np.linalg.norm(res.joints_world[v] - take.joints_world[v],
                                               axis=-1).mean())
            key = method + ("_egoallo_schedule" if schedule else "")
            p = {**DEFAULT_PARAMS, **params}
            figures[f"{key}_s"] = round(wall, 2)
            figures[f"{key}_rtf"] = round(wall / duration, 3)
            figures[f"{key}_cpu_s"] = round(cpu, 2)
            figures[f"{key}_guidance_s"] = round(g, 2)
            figures[f"{key}_mpjpe_cm"] = round(mpjpe, 2)
            print(f"{key:>24}: {wall:6.1f} s (CPU {cpu:.1f} s), real-time factor "
                  f"{wall / duration:.3f} "
                  f"(guidance {g:.1f} s; inner {p['inner_iters']} it from step "
                  f"{p['inner_from_step']}, post {p['post_iters']} it); MPJPE vs truth "
                  f"{mpjpe:.1f} cm")
        figures["roshi_goal_rtf"] = 1.0

        # memory: stream a long take
        long = synthetic_pose_take(seconds=long_minutes * 60, seed=2, gaps=False)
        base = _rss_mb()
        t0 = time.perf_counter()
        run_method("roshi", long.inputs, MethodConfig(
            device=a.device, prior_path=prior_path,
            params={"steps": 1, "inner_iters": 0, "post_iters": 1, "threads": a.threads}))
        wall = time.perf_counter() - t0
        peak = _rss_mb()
        grown = max(peak - base, 0.0)
        figures["memory_take_min"] = long_minutes
        figures["peak_rss_mb"] = round(peak, 1)
        figures["rss_growth_mb"] = round(grown, 1)
        figures["rss_growth_mb_per_min"] = round(grown / long_minutes, 2)
        figures["rss_growth_mb_30min_est"] = round(grown / long_minutes * 30.0, 1)
        print(f"memory: {long_minutes:g}-min take streamed in {wall:.1f} s (1 step): peak RSS "
              f"{peak:.0f} MB, grown {grown:.0f} MB ({grown / long_minutes:.1f} MB per take "
              f"minute, ~{grown / long_minutes * 30:.0f} MB for 30 min)")
    if a.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
