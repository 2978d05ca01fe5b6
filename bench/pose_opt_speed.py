"""Speed (real-time factor) and accuracy of the roshi-opt pose method on a synthetic take.

    python bench/pose_opt_speed.py [--quick] [--json] [--threads N] [--seconds S] [--mocap DIR]

A 5-minute synthetic take at 30 fps (`roshi_engine.pose.synthetic`: marching and standing,
3° IMU noise with 1 % outliers, 5 mm / 1° head noise, a tracker gap and a head gap; --quick: 1
minute) is run through `run_roshi_opt` (everything the method does, residual bookkeeping
included). Reports the processing time, the real-time factor (processing time / take duration;
the issue's goal: <= 0.25 on the 2-core CPU), the same from the process's CPU time (robust to
other processes sharing the cores), L-BFGS iterations, and the MPJPE of the IMU-baseline
initialisation, the warm start and the optimised motion against the truth. Torch runs on
`--threads` CPU threads (roshi-opt's `cpu_threads`, default 1).

`--mocap DIR` (a folder of Bandai Namco BVH files, e.g. ../shared/data/motion/bandai-namco)
adds the accuracy on nine real motions: each clip mapped to SMPL (`evaluation.skeleton_map`),
at 30 fps on a skeleton fitted to its joints, with the same noise (3° IMU, 5 mm / 1° head) and
a floor placed under the standing ankles; MPJPE of the initialisation, the warm start and the
optimised motion, and the deepest foot joint below the floor.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch
from _common import emit_json  # noqa: E402  (sets sys.path)

from roshi_engine.pose.methods import MethodConfig
from roshi_engine.pose.methods.optimize import initial_state, run_roshi_opt, warm_start
from roshi_engine.pose.synthetic import synthetic_pose_take

MOCAP_CLIPS = ("walk_normal_001", "run_active_001", "byebye_happy_001", "kick_normal_001",
               "punch_normal_002", "walk-left_old_001", "dance-short_normal_001",
               "guide_normal_001", "slash_normal_001")


def _mpjpe_cm(J: np.ndarray, J_true: np.ndarray) -> float:
    return float(np.linalg.norm(J - J_true, axis=-1).mean() * 100.0)


def _mocap_inputs(path, rng: np.random.Generator):
    """(PoseInputs, true joints (T, 22, 3)) of a BVH clip (module docstring)."""
    from roshi_engine.body.fk import cpf_pose, fk_numpy, global_to_local
    from roshi_engine.body.skeleton import skeleton_from_joints
    from roshi_engine.evaluation.skeleton_map import read_bvh_as_smpl
    from roshi_engine.geometry.so3 import matrix_to_quat, quat_multiply, quat_to_matrix, so3_exp
    from roshi_engine.pose.contacts import foot_rest_heights_m
    from roshi_engine.pose.inputs import SEGMENT_JOINTS, PoseInputs
    m = read_bvh_as_smpl(path)
    step = max(1, int(round(m.fps / 30.0)))
    G = quat_to_matrix(m.R_world_B[::step])
    Jm = m.joints_world[::step]
    T = G.shape[0]
    sk = skeleton_from_joints(Jm)
    R_root, R_local = global_to_local(G)
    J, G = fk_numpy(R_root, Jm[:, 0], R_local, sk.offsets_m)
    rest = foot_rest_heights_m(sk)
    floor_z = float(np.percentile((J[:, [7, 8], 2] - rest[:2]).min(axis=1), 5))
    R_imu = G[:, list(SEGMENT_JOINTS)] @ so3_exp(rng.normal(0, np.deg2rad(3.0), (T, 9, 3)))
    Tc = cpf_pose(G, J, sk.T_head_cpf)
    Tc[:, :4] = quat_multiply(Tc[:, :4], matrix_to_quat(
        so3_exp(rng.normal(0, np.deg2rad(1.0), (T, 3)))))
    Tc[:, 4:] += rng.normal(0, 0.005, (T, 3))
    inputs = PoseInputs(t_ns=np.round(np.arange(T) * 1e9 / 30.0).astype(np.int64), R_world_B=R_imu,
                        bone_valid=np.ones((T, 9), bool), T_world_cpf=Tc,
                        head_valid=np.ones(T, bool), floor_z=floor_z, R_world_Wp=np.eye(3),
                        calibration_versions=np.ones(T, np.int64), skeleton=sk, session_dir="")
    return inputs, J


def mocap_figures(folder: str, params: dict | None = None) -> dict:
    from pathlib import Path
    rng = np.random.default_rng(0)
    params = params or {}
    rows = []
    for clip in MOCAP_CLIPS:
        hits = sorted(Path(folder).rglob(f"*{clip}*.bvh"))
        if not hits:
            continue
        inputs, J = _mocap_inputs(hits[0], rng)
        off = inputs.skeleton.offsets_m
        res = run_roshi_opt(inputs, MethodConfig(params=params))
        e = [_mpjpe_cm(S.joints(off), J) for S in (initial_state(inputs), warm_start(inputs))]
        e.append(_mpjpe_cm(res.joints_world.astype(np.float64), J))
        below = float(inputs.floor_z - res.joints_world[:, [7, 8, 10, 11], 2].min()) * 100.0
        rows.append(e + [below])
        print(f"  {clip:<26} init {e[0]:5.2f}  warm {e[1]:5.2f}  opt {e[2]:5.2f} cm  "
              f"deepest foot joint {below:5.1f} cm below the floor")
    if not rows:
        raise SystemExit(f"no Bandai Namco BVH clips under {folder}")
    r = np.mean(rows, axis=0)
    return {"mocap_clips": len(rows), "mocap_mpjpe_init_cm": round(float(r[0]), 2),
            "mocap_mpjpe_warm_start_cm": round(float(r[1]), 2),
            "mocap_mpjpe_opt_cm": round(float(r[2]), 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 1-minute take")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads of the solver (its cpu_threads param; default 1)")
    ap.add_argument("--seconds", type=float, default=None, help="take duration (s)")
    ap.add_argument("--device", default="cpu", choices=("cpu", "cuda"))
    ap.add_argument("--mocap", default=None, help="folder of Bandai Namco BVH clips")
    ap.add_argument("--params", default="{}", help="roshi-opt params as JSON (default: none)")
    a = ap.parse_args()
    torch.set_num_threads(max(1, a.threads))
    seconds = a.seconds or (60.0 if a.quick else 300.0)
    take = synthetic_pose_take(seconds, seed=1)
    inputs = take.inputs
    off = inputs.skeleton.offsets_m
    t0, c0 = time.perf_counter(), time.process_time()
    params = {"cpu_threads": max(1, a.threads), **json.loads(a.params)}
    result = run_roshi_opt(inputs, MethodConfig(device=a.device, params=params))
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    prov = result.provenance
    J_true = take.joints_world
    figures = {
        "take_s": round(inputs.duration_s, 1),
        "frames": len(inputs),
        "device": a.device,
        "torch_threads": torch.get_num_threads(),
        "processing_s": round(dt, 2),
        "solve_s": prov["seconds"],
        "real_time_factor": round(dt / inputs.duration_s, 4),
        "cpu_s": round(cpu, 2),
        "cpu_real_time_factor": round(cpu / inputs.duration_s, 4),
        "windows": prov["windows"],
        "lbfgs_iterations": prov["iterations"],
        "function_evaluations": prov["function_evaluations"],
        "mpjpe_init_cm": round(_mpjpe_cm(initial_state(inputs).joints(off), J_true), 2),
        "mpjpe_warm_start_cm": round(_mpjpe_cm(warm_start(inputs).joints(off), J_true), 2),
        "mpjpe_opt_cm": round(_mpjpe_cm(result.joints_world.astype(np.float64), J_true), 2),
        "weighted_objective_init": round(prov["residuals"]["initial_weighted_total"], 2),
        "weighted_objective_final": round(prov["residuals"]["final_weighted_total"], 2),
    }
    if a.mocap:
        figures.update(mocap_figures(a.mocap, params))
    for k, v in figures.items():
        print(f"{k:<28}{v:>12}")
    if a.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
