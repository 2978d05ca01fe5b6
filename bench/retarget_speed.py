"""Retargeting speed (frames/s) to the Unitree G1 on real mocap, with the readiness figures.

    python bench/retarget_speed.py [--quick] [--json] [--iterations N] [--robot-model PATH]

Clips: Bandai Namco Research motion dataset 1 (BVH, 30 fps) read with
`evaluation.skeleton_map.read_bvh_as_smpl`; foot contacts estimated from the foot motion
(`targets.estimate_foot_contacts`). Full run: a 63 s dance, a 16 s walk, a 16 s sword slash and
a 5 s run (3,000 frames); --quick: a 6.5 s walk. Robot model: --robot-model, else
$MENAGERIE_ROOT, else the copy in ../shared/data/robots/unitree_g1 beside the checkout.
Timing covers `retarget_motion` (targets + IK, first-frame convergence included), one thread:
wall clock (`fps_wall`, from `RetargetResult.solve_s`) and CPU time of the process (`fps_cpu`,
the figure that does not depend on other jobs sharing the machine). The issue's goal is
>= 200 frames/s (GMR reports 35-70 FPS). Figures only: nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np
from _common import REPO, emit_json  # noqa: E402  (sets sys.path)

from roshi_engine.evaluation.skeleton_map import read_bvh_as_smpl
from roshi_engine.export.retarget.ik import RetargetConfig, retarget_motion
from roshi_engine.export.retarget.model import load_robot_model
from roshi_engine.export.retarget.report import readiness_report
from roshi_engine.export.retarget.robots import UNITREE_G1
from roshi_engine.export.retarget.targets import estimate_foot_contacts

DATA = REPO.parent / "shared" / "data"
CLIPS_FULL = ("dataset-1_dance-short_normal_001.bvh", "dataset-1_walk_not-confident_001.bvh",
              "dataset-1_slash_normal_002.bvh", "dataset-1_run_sad_001.bvh")
CLIPS_QUICK = ("dataset-1_walk_normal_001.bvh",)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--iterations", type=int, default=RetargetConfig().iterations)
    ap.add_argument("--robot-model", default=None)
    a = ap.parse_args()
    try:
        import torch
        torch.set_num_threads(1)
    except ImportError:
        pass
    model_path = a.robot_model
    if model_path is None and not os.environ.get("MENAGERIE_ROOT"):
        model_path = DATA / "robots" / "unitree_g1"
    rm = load_robot_model(UNITREE_G1, model_path)
    cfg = RetargetConfig(iterations=a.iterations)
    clip_dir = DATA / "motion" / "bandai-namco" / "dataset-1"
    frames = 0
    wall = cpu = 0.0
    skate, pen, track_mean, track_max, limit_frames, speed_frames, self_frames = ([] for _ in
                                                                                  range(7))
    for name in (CLIPS_QUICK if a.quick else CLIPS_FULL):
        motion = read_bvh_as_smpl(clip_dir / name)
        contacts = estimate_foot_contacts(motion.joints_world, motion.fps)
        c0 = time.process_time()
        res = retarget_motion(motion.joints_world, motion.R_world_B, contacts, motion.fps, rm,
                              config=cfg)
        cpu += time.process_time() - c0
        wall += res.solve_s
        frames += res.num_frames
        rep = readiness_report(res)["summary"]
        skate.append(rep["foot_skate_cm"]["max"])
        pen.append(rep["penetration_cm"]["max"])
        track_mean.append(rep["tracking"]["position_cm"]["mean"])
        track_max.append(rep["tracking"]["position_cm"]["max"])
        limit_frames.append(rep["joint_limit"]["frames"])
        speed_frames.append(rep["velocity"]["frames"])
        self_frames.append(rep["self_collision"]["frames"])
        fps_clip = res.num_frames / res.solve_s
        print(f"{Path(name).stem:<36} {res.num_frames:>5} frames {fps_clip:6.0f} fps  "
              f"skate {skate[-1]:.2f} cm  pen {pen[-1]:.2f} cm  track {track_mean[-1]:.1f}/"
              f"{track_max[-1]:.1f} cm  self-coll {self_frames[-1]}  qp-fail {res.qp_failures}")
    figures = {
        "frames": frames,
        "iterations_per_frame": cfg.iterations,
        "fps_wall": round(frames / wall, 1),
        "fps_cpu": round(frames / max(cpu, 1e-9), 1),
        "foot_skate_max_cm": round(max(skate), 3),
        "penetration_max_cm": round(max(pen), 3),
        "tracking_mean_cm": round(float(np.mean(track_mean)), 2),
        "tracking_max_cm": round(max(track_max), 2),
        "joint_limit_frames": int(sum(limit_frames)),
        "speed_limit_frames": int(sum(speed_frames)),
        "self_collision_frames": int(sum(self_frames)),
    }
    for k, v in figures.items():
        print(f"{k:<26}{v:>10}")
    if a.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
