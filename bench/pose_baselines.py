"""Speed (and exact-data accuracy) of the IMU baselines on a 10-minute synthetic take.

    python bench/pose_baselines.py [--quick] [--json]

A synthetic session (the pose tests' generator, `tests/engine/_pose_synth.py`): 9 trackers at
100 Hz through known mounts and IMU worlds, a calibration version with the true values, a
30 Hz head trajectory from the same motion (pelvis pitching, spine bending, limbs swinging,
walking on a circle). Measured: `load_pose_inputs` (samples -> calibrated bones on the 30 Hz
grid, world yaw) and each method alone (`run_method`), as real-time factors (wall time / take
duration; goal <= 0.02 for each method), plus the mean joint error against the true motion (IMU
data exact; imu-naive's error is its fixed head->root offset). --quick: a 1-minute take. With
--json the last line is one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import emit_json  # noqa: E402  (sets sys.path)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    import torch
    torch.set_num_threads(1)

    from roshi_engine.pose.inputs import load_pose_inputs
    from roshi_engine.pose.methods import MethodConfig, run_method
    from tests.engine._pose_synth import write_synth_session

    minutes = 1.0 if args.quick else 10.0
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        take = write_synth_session(Path(tmp) / "take", duration_s=minutes * 60, imu_hz=100.0,
                                   tilt=True, spine="chain")
        write_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        inputs = load_pose_inputs(take.path)
        load_s = time.perf_counter() - t0
        duration = inputs.duration_s
        figures = {"take_minutes": minutes, "frames": len(inputs), "imu_samples": 9 * int(
            round((minutes * 60 + 0.6) * 100)), "write_session_s": round(write_s, 3),
            "load_inputs_s": round(load_s, 3), "load_inputs_rtf": load_s / duration}
        print(f"take: {minutes:g} min, {len(inputs)} frames at 30 Hz; "
              f"load_pose_inputs {load_s:.2f} s (real-time factor {load_s / duration:.4f})")
        configs = {"imu-naive": MethodConfig(),
                   "imu-root": MethodConfig(params={"root_source": "chain"})}
        for name, cfg in configs.items():
            run_method(name, inputs, cfg)  # warm-up (imports, torch kernels)
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                res = run_method(name, inputs, cfg)
                times.append(time.perf_counter() - t0)
            best = min(times)
            idx = np.searchsorted(take.t_head_ns, inputs.t_ns)
            err_cm = 100 * float(np.linalg.norm(res.joints_world - take.joints[idx],
                                                axis=-1).mean())
            key = name.replace("-", "_")
            figures[f"{key}_s"] = round(best, 4)
            figures[f"{key}_rtf"] = best / duration
            figures[f"{key}_mpjpe_cm"] = round(err_cm, 3)
            print(f"{name:>9}: {best:.3f} s, real-time factor {best / duration:.5f} "
                  f"(goal <= 0.02), mean joint error vs truth {err_cm:.2f} cm")
    if args.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
