"""Export speed and size per format (AMASS, BVH, CSV, MCAP, robot episode) and face-blur cost.

    python bench/export_formats.py [--quick] [--json]

Input: a synthetic take (a smooth random body motion at 30 Hz, built by forward kinematics on the
default skeleton) of 300 s (--quick: 30 s), nine trackers at 100 Hz for MCAP, and the head pose
at 30 Hz. Each writer runs once on arrays (`export.formats.*.write_*`); timings are wall and CPU
seconds of that call (CPU time does not depend on other jobs sharing the machine). Face blur:
`face_blur.anonymize_image` on a 1408 x 1408 frame (Aria RGB size) and a 640 x 480 frame of
noise (no faces: the cost of the search itself), default config. Figures only.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import emit_json  # noqa: E402  (sets sys.path)

from roshi_engine.body.fk import fk_numpy
from roshi_engine.body.skeleton import default_skeleton
from roshi_engine.export.formats.amass import write_amass
from roshi_engine.export.formats.bvh_writer import write_bvh
from roshi_engine.export.formats.csv_export import write_csv
from roshi_engine.export.formats.face_blur import anonymize_image
from roshi_engine.export.formats.mcap_export import HeadPoses, ImuStream, write_mcap
from roshi_engine.export.formats.motion import BodyMotion
from roshi_engine.export.formats.robot_episode import write_robot_episode
from roshi_engine.geometry.so3 import quat_multiply, quat_normalize, quat_to_matrix, rotvec_to_quat

T0 = 1_800_000_000_000_000_000


def _motion(seconds: float, fps: float = 30.0) -> BodyMotion:
    T = int(seconds * fps)
    rng = np.random.default_rng(0)
    s = np.arange(T)[:, None, None] / fps
    a, b = rng.normal(scale=0.5, size=(2, 1, 21, 3))
    bq = rotvec_to_quat(a + np.sin(2.0 * s) * b)
    up = rotvec_to_quat(np.array([np.pi / 2, 0.0, 0.0]))
    q_root = quat_multiply(rotvec_to_quat(np.stack([np.zeros(T), np.zeros(T),
                                                    0.3 * s[:, 0, 0]], 1)), up)
    t_root = np.stack([np.cos(0.1 * s[:, 0, 0]), np.sin(0.1 * s[:, 0, 0]), np.full(T, 0.95)], 1)
    sk = default_skeleton()
    joints, _ = fk_numpy(quat_to_matrix(q_root), t_root, quat_to_matrix(bq), sk.offsets_m)
    return BodyMotion(t_ns=T0 + np.round(np.arange(T) * 1e9 / fps).astype(np.int64),
                      body_quats=bq, T_world_root=np.concatenate([q_root, t_root], 1),
                      joints_world=joints, offsets_m=sk.offsets_m,
                      contacts=rng.uniform(size=(T, 21)).astype(np.float32))


def _timed(fn):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w0, time.process_time() - c0


def _size(p: Path) -> int:
    return sum(f.stat().st_size for f in p.rglob("*") if f.is_file()) if p.is_dir() else \
        p.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    seconds = 30.0 if a.quick else 300.0
    m = _motion(seconds)
    T = len(m)
    rng = np.random.default_rng(1)
    n_imu = int(seconds * 100)
    imu = {f"tracker_{k}": ImuStream(T0 + np.arange(n_imu) * 10_000_000,
                                     quat_normalize(rng.normal(size=(n_imu, 4))),
                                     rng.normal(size=(n_imu, 3)), rng.normal(size=(n_imu, 3)),
                                     np.full(n_imu, np.nan)) for k in range(9)}
    head = HeadPoses(m.t_ns, m.T_world_root, np.ones(T, bool))
    figures: dict = {"seconds": seconds, "frames": T, "imu_messages": 9 * n_imu}
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        jobs = {
            "amass": lambda: write_amass(m, d / "t.npz"),
            "bvh": lambda: write_bvh(m, d / "t.bvh"),
            "csv": lambda: write_csv(m, d / "t.csv"),
            "mcap_body": lambda: write_mcap(d / "b.mcap", motion=m, head=head),
            "mcap_imu": lambda: write_mcap(d / "i.mcap", imu=imu),
            "robot_episode": lambda: write_robot_episode(d / "ep", m),
        }
        for name, fn in jobs.items():
            _, wall, cpu = _timed(fn)
            out = {"amass": d / "t.npz", "bvh": d / "t.bvh", "csv": d / "t.csv",
                   "mcap_body": d / "b.mcap", "mcap_imu": d / "i.mcap",
                   "robot_episode": d / "ep"}[name]
            n = 9 * n_imu if name == "mcap_imu" else T
            figures[f"{name}_wall_s"] = round(wall, 3)
            figures[f"{name}_cpu_s"] = round(cpu, 3)
            figures[f"{name}_items_per_s_cpu"] = round(n / max(cpu, 1e-9))
            figures[f"{name}_bytes"] = _size(out)
            print(f"{name:14s} {wall:7.2f} s wall {cpu:7.2f} s CPU  {n / max(cpu, 1e-9):9.0f} "
                  f"{'msg' if name == 'mcap_imu' else 'frames'}/s CPU  {_size(out) / 1e6:8.2f} MB")
    for h, w in ((1408, 1408), (480, 640)):
        img = np.random.default_rng(2).integers(0, 256, size=(h, w, 3), dtype=np.uint8)
        _, wall, cpu = _timed(lambda: anonymize_image(img))
        figures[f"face_blur_{w}x{h}_cpu_s"] = round(cpu, 3)
        print(f"face blur {w}x{h}: {wall:.2f} s wall, {cpu:.2f} s CPU per frame")
    if a.json:
        emit_json(figures)


if __name__ == "__main__":
    main()
