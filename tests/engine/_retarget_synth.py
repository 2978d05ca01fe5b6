"""Synthetic human takes for the retargeting tests: forward kinematics of the default skeleton.

`synthetic_take()` (3 s at 30 fps, world Z up, floor z = 0, facing +x): 0-1 s standing with the
right arm waving, 1-2 s a squat with both feet planted, 2-3 s the left leg lifted and put back
(right foot planted throughout). The root is placed so that the right ankle never moves; the left
ankle moves only while lifted. Contacts: the ankles' planted masks (1/0).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from roshi_engine.body import topology as smpl
from roshi_engine.body.fk import fk_numpy
from roshi_engine.body.skeleton import ANKLE_HEIGHT_FRACTION, default_skeleton
from roshi_engine.export.retarget.targets import R_WORLD_HUMAN_REST
from roshi_engine.geometry.so3 import so3_exp

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
G1_DIR = DATA / "robots" / "unitree_g1"
BANDAI = DATA / "motion" / "bandai-namco" / "dataset-1"


def _rx(a: float) -> np.ndarray:
    return so3_exp(np.array([a, 0.0, 0.0]))


def _ry(a: float) -> np.ndarray:
    return so3_exp(np.array([0.0, a, 0.0]))


def _rz(a: float) -> np.ndarray:
    return so3_exp(np.array([0.0, 0.0, a]))


def synthetic_take(fps: float = 30.0, seconds: float = 3.0, height_m: float = 1.75):
    """(joints_world (T, 22, 3), R_world_B (T, 22, 3, 3), contacts (T, 21), fps, R_local
    (T, 21, 3, 3), skeleton)."""
    sk = default_skeleton(height_m)
    T = int(round(seconds * fps))
    t = np.arange(T) / fps
    R_local = np.tile(np.eye(3), (T, 21, 1, 1))
    planted = np.ones((T, 2), dtype=bool)  # left, right

    def L(j: int) -> int:
        return j - 1

    for i, ti in enumerate(t):
        R_local[i, L(smpl.LEFT_SHOULDER)] = _rz(np.radians(-70))
        wave = 40 * np.sin(2 * np.pi * ti) if ti < 1 else 0.0
        R_local[i, L(smpl.RIGHT_SHOULDER)] = _rz(np.radians(70 - wave))
        R_local[i, L(smpl.LEFT_ELBOW)] = _ry(np.radians(-20))
        R_local[i, L(smpl.RIGHT_ELBOW)] = _ry(np.radians(20))
        if 1 <= ti < 2:
            th = np.radians(35) * np.sin(np.pi * (ti - 1))
            for h, k, a in ((smpl.LEFT_HIP, smpl.LEFT_KNEE, smpl.LEFT_ANKLE),
                            (smpl.RIGHT_HIP, smpl.RIGHT_KNEE, smpl.RIGHT_ANKLE)):
                R_local[i, L(h)] = _rx(-th)
                R_local[i, L(k)] = _rx(2 * th)
                R_local[i, L(a)] = _rx(-th)
        if 2.2 <= ti < 2.8:
            th = np.radians(40) * np.sin(np.pi * (ti - 2.2) / 0.6)
            R_local[i, L(smpl.LEFT_HIP)] = _rx(-th)
            R_local[i, L(smpl.LEFT_KNEE)] = _rx(1.5 * th)
            planted[i, 0] = False
    R_root = np.tile(R_WORLD_HUMAN_REST, (T, 1, 1))
    J0, R_world_B = fk_numpy(R_root, np.zeros((T, 3)), R_local, sk.offsets_m)
    fixed = np.array([0.3, J0[0, smpl.RIGHT_ANKLE, 1], ANKLE_HEIGHT_FRACTION * sk.height_m])
    J = J0 + (fixed - J0[:, smpl.RIGHT_ANKLE])[:, None]
    contacts = np.zeros((T, 21), dtype=np.float32)
    contacts[:, smpl.LEFT_ANKLE - 1] = planted[:, 0]
    contacts[:, smpl.RIGHT_ANKLE - 1] = planted[:, 1]
    return J, R_world_B, contacts, fps, R_local, sk
