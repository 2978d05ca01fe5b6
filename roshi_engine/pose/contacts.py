"""Foot-contact estimation from joint trajectories: height above the floor and speed.

A foot joint (left/right ankle 7/8, left/right foot 10/11) is in contact when it is near its
standing height and nearly still. Per frame and joint the probability is the product of two
logistic ramps,

    p = sigmoid((h_margin - h) / h_scale) * sigmoid((v_max - v) / v_scale),

where `h` (m) is the joint's height above the floor minus its height when standing in the rest
pose (`foot_rest_heights_m`; an ankle stands ~8 cm above the floor for a 1.70 m body) and `v`
(m/s) its speed (central differences). Results use the PoseResult layout: (T, 21) float32 over
joints 1..21 (joint j at column j - 1; the feet are columns 6, 7, 9, 10), zero for every joint
that is not a foot joint.

Used by `pose.methods.optimize` (roshi-opt), reusable by any method that needs contact labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from roshi_engine.body.skeleton import Skeleton, pelvis_height_m, rest_joints
from roshi_engine.body.topology import LEFT_ANKLE, LEFT_FOOT, NUM_JOINTS, RIGHT_ANKLE, RIGHT_FOOT

__all__ = ["FOOT_JOINTS", "ContactConfig", "foot_rest_heights_m", "foot_contact_probabilities",
           "estimate_foot_contacts"]

FOOT_JOINTS: tuple[int, ...] = (LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT)
"""SMPL joints whose contacts are estimated (7, 8, 10, 11)."""


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of the contact ramps (module docstring)."""

    height_margin_m: float = 0.05
    """Height above the standing height at which p_height = 0.5 (m)."""
    height_scale_m: float = 0.015
    """Width of the height ramp (m)."""
    speed_max_mps: float = 0.3
    """Speed at which p_speed = 0.5 (m/s)."""
    speed_scale_mps: float = 0.08
    """Width of the speed ramp (m/s)."""


def foot_rest_heights_m(skeleton: Skeleton) -> np.ndarray:
    """(4,) metres: height above the floor of `FOOT_JOINTS` when standing in the rest pose."""
    P = rest_joints(skeleton)
    return pelvis_height_m(skeleton) + P[list(FOOT_JOINTS), 1]


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


def foot_contact_probabilities(feet_world: npt.ArrayLike, floor_z: float, fps: float,
                               rest_heights_m: npt.ArrayLike,
                               config: ContactConfig = ContactConfig()) -> np.ndarray:
    """(T, 4) contact probabilities of `FOOT_JOINTS` from their positions (T, 4, 3) (m, Z up);
    non-finite positions give 0 (module docstring for the formula)."""
    feet = np.asarray(feet_world, dtype=np.float64)
    if feet.ndim != 3 or feet.shape[1:] != (len(FOOT_JOINTS), 3):
        raise ValueError(f"feet_world must be (T, 4, 3), got {feet.shape}")
    T = feet.shape[0]
    if T == 0:
        return np.zeros((0, len(FOOT_JOINTS)))
    rest = np.asarray(rest_heights_m, dtype=np.float64).reshape(len(FOOT_JOINTS))
    h = feet[..., 2] - float(floor_z) - rest
    v = (np.linalg.norm(np.gradient(feet, axis=0), axis=-1) * float(fps) if T > 1
         else np.zeros((T, len(FOOT_JOINTS))))
    with np.errstate(invalid="ignore"):
        p = (_sigmoid((config.height_margin_m - h) / config.height_scale_m)
             * _sigmoid((config.speed_max_mps - v) / config.speed_scale_mps))
    return np.where(np.isfinite(p), p, 0.0)


def estimate_foot_contacts(joints_world: npt.ArrayLike, floor_z: float, fps: float,
                           rest_heights_m: npt.ArrayLike, config: ContactConfig = ContactConfig()
                           ) -> np.ndarray:
    """(T, 21) float32 contact probabilities from joint positions (T, 22, 3) in a Z-up world (m).

    `floor_z`: floor height (world z, m); `fps`: frame rate (Hz); `rest_heights_m` (4,): standing
    heights of `FOOT_JOINTS` above the floor (`foot_rest_heights_m`). Frames with non-finite
    joints get probability 0; joints other than `FOOT_JOINTS` get 0.
    """
    J = np.asarray(joints_world, dtype=np.float64)
    if J.ndim != 3 or J.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints_world must be (T, 22, 3), got {J.shape}")
    out = np.zeros((J.shape[0], NUM_JOINTS - 1), dtype=np.float32)
    out[:, [j - 1 for j in FOOT_JOINTS]] = foot_contact_probabilities(
        J[:, list(FOOT_JOINTS)], floor_z, fps, rest_heights_m, config)
    return out
