"""Human motion -> robot-sized IK targets: per-limb scaling, foot contacts held flat on the floor.

Inputs are a take on the SMPL 22-joint topology in a Z-up world (metres): `joints_world`
(T, 22, 3) and bone rotations `R_world_B` (T, 22, 3, 3) in the SMPL bone convention
(`roshi_engine.body.topology`). The robot's world is the same world with its floor at z = 0.

Scaling (`robots` module docstring for the anchor kinds):
- `s` = the robot's standing pelvis height above its ankles / the human's (pelvis-to-hip drop plus
  thigh plus shin, median bone lengths of the take): the leg-length ratio.
- Root: horizontally `xy0 + s (xy - xy0)` about the first frame's pelvis, vertically
  `ankle_height_robot + s (z - z_ankle_planted)` where `z_ankle_planted` is the human's ankle
  height when a foot is planted (median over contact frames; without contacts the 5th percentile
  of the lower ankle) -- so a standing human makes a standing robot with its soles on z = 0.
- Rigid anchors: the robot's own offset rotated by the parent's target rotation; limb anchors: the
  robot's segment length along the human bone direction.

Contacts: a foot is planted while the contact probability of its joints (`FootSpec.contact_joints`)
is above a threshold; gaps of at most `max_gap_frames` are bridged and phases shorter than
`min_contact_frames` dropped. A planted foot's target is held for the whole phase at its
position at touch-down with the sole on the floor (ankle at the robot's ankle height) and its
rotation reduced to the heading (flat foot). Around each phase the target blends from/to the
free target over `blend_frames`. Swing-foot targets never go below the planted height.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roshi_engine.body import topology as smpl
from roshi_engine.export.retarget.robots import RobotSpec
from roshi_engine.geometry.so3 import matrix_to_quat, quat_slerp, quat_to_matrix

__all__ = [
    "R_WORLD_HUMAN_REST",
    "RobotGeometry",
    "RobotTargets",
    "contact_phases",
    "estimate_foot_contacts",
    "build_targets",
]

R_WORLD_HUMAN_REST = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
"""The human rest pose facing world +x (the robot's forward): canonical body x (left) -> world y,
y (up) -> world z, z (forward) -> world x."""


@dataclass(frozen=True)
class RobotGeometry:
    """The robot's anchors measured in its T-pose (`RobotSpec.tpose`), base at the identity."""

    anchor_names: tuple[str, ...]
    parents: tuple[int, ...]
    """Parent anchor index per anchor (-1 for the root)."""
    kinds: tuple[str, ...]
    joints: tuple[int, ...]
    """SMPL joint per anchor."""
    offsets: np.ndarray
    """(A, 3) rigid anchors: offset from the parent anchor in the parent's frame (m)."""
    lengths: np.ndarray
    """(A,) limb anchors: distance from the parent anchor (m)."""
    R_B_link: np.ndarray
    """(A, 3, 3) fixed rotation from the robot body's frame to the human bone frame."""
    pelvis_above_ankle: float
    """Standing height of the root anchor above the ankle anchors (m)."""
    ankle_height: float
    """Height of the ankle anchors above the floor with the foot flat (m)."""
    feet: tuple[int, ...]
    """Anchor index of each foot (`RobotSpec.feet` order)."""


@dataclass(frozen=True)
class RobotTargets:
    """Per-frame robot-sized targets for every anchor (world, robot floor at z = 0)."""

    anchor_names: tuple[str, ...]
    positions: np.ndarray
    """(T, A, 3) metres."""
    rotations: np.ndarray
    """(T, A, 3, 3) R_world_link."""
    planted: np.ndarray
    """(T, F) bool: foot f held on the floor (F = len(RobotSpec.feet))."""
    scale: float
    """The leg-length ratio s (robot / human)."""
    human_ankle_planted_z: float
    """World z of the human's ankle joints when planted (m)."""


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def contact_phases(prob: np.ndarray, *, threshold: float = 0.5, min_frames: int = 3,
                   max_gap_frames: int = 2) -> np.ndarray:
    """(T,) bool planted mask from (T,) contact probabilities: above `threshold`, gaps of at most
    `max_gap_frames` bridged, phases shorter than `min_frames` dropped."""
    on = np.asarray(prob, dtype=np.float64) > threshold
    T = on.shape[0]

    def runs(mask: np.ndarray) -> list[tuple[int, int]]:
        edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
        return list(zip(np.where(edges == 1)[0], np.where(edges == -1)[0]))

    out = on.copy()
    for s, e in runs(~on):
        if s > 0 and e < T and e - s <= max_gap_frames:
            out[s:e] = True
    for s, e in runs(out):
        if e - s < min_frames:
            out[s:e] = False
    return out


def estimate_foot_contacts(joints_world: np.ndarray, fps: float, *, max_speed: float = 0.3,
                           max_height: float = 0.06) -> np.ndarray:
    """(T, 21) contact probabilities (0/1) of joints 1..21 from the motion alone, for the ankle
    and toe joints (others 0): planted where the joint moves slower than `max_speed` m/s and is
    within `max_height` m of its own low (5th percentile) height."""
    J = np.asarray(joints_world, dtype=np.float64)
    T = J.shape[0]
    out = np.zeros((T, smpl.NUM_JOINTS - 1), dtype=np.float32)
    for j in (smpl.LEFT_ANKLE, smpl.RIGHT_ANKLE, smpl.LEFT_FOOT, smpl.RIGHT_FOOT):
        p = J[:, j]
        if T < 2:
            continue
        v = np.zeros(T)
        v[1:-1] = np.linalg.norm(p[2:] - p[:-2], axis=-1) * fps / 2.0
        v[0], v[-1] = v[1], v[-2]
        low = np.percentile(p[:, 2], 5.0)
        out[:, j - 1] = ((v < max_speed) & (p[:, 2] < low + max_height)).astype(np.float32)
    return out


def _heading_only(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation about world z that keeps R's x axis heading (flat foot)."""
    x = R[..., :, 0].copy()
    x[..., 2] = 0.0
    x = _unit(x)
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), x.shape)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def _bone_length(J: np.ndarray, a: int, b: int) -> float:
    return float(np.median(np.linalg.norm(J[:, a] - J[:, b], axis=-1)))


def build_targets(robot: RobotSpec, geometry: RobotGeometry, joints_world: np.ndarray,
                  R_world_B: np.ndarray, contacts: np.ndarray | None, fps: float, *,
                  contact_threshold: float = 0.5, min_contact_frames: int = 3,
                  max_gap_frames: int = 2, blend_frames: int = 3) -> RobotTargets:
    """Robot-sized targets of every anchor for a take (module docstring).

    joints_world (T, 22, 3) m, R_world_B (T, 22, 3, 3), contacts (T, 21) probabilities of joints
    1..21 or None (then `estimate_foot_contacts`), fps the frame rate (Hz).
    """
    J = np.asarray(joints_world, dtype=np.float64)
    Rb = np.asarray(R_world_B, dtype=np.float64)
    T = J.shape[0]
    if contacts is None:
        contacts = estimate_foot_contacts(J, fps)
    contacts = np.asarray(contacts, dtype=np.float64)
    g = geometry
    A = len(g.anchor_names)

    planted = np.zeros((T, len(robot.feet)), dtype=bool)
    for f, foot in enumerate(robot.feet):
        prob = np.max(np.stack([contacts[:, j - 1] for j in foot.contact_joints]), axis=0)
        planted[:, f] = contact_phases(prob, threshold=contact_threshold,
                                       min_frames=min_contact_frames,
                                       max_gap_frames=max_gap_frames)

    # --- scale: standing pelvis-above-ankle heights
    up = Rb[:, smpl.PELVIS, :, 1]
    drop = -np.median(np.concatenate([np.sum((J[:, h] - J[:, 0]) * up, axis=-1)
                                      for h in (smpl.LEFT_HIP, smpl.RIGHT_HIP)]))
    leg = 0.5 * (_bone_length(J, smpl.LEFT_HIP, smpl.LEFT_KNEE)
                 + _bone_length(J, smpl.RIGHT_HIP, smpl.RIGHT_KNEE)
                 + _bone_length(J, smpl.LEFT_KNEE, smpl.LEFT_ANKLE)
                 + _bone_length(J, smpl.RIGHT_KNEE, smpl.RIGHT_ANKLE))
    human_height = max(float(drop) + leg, 1e-3)
    s = g.pelvis_above_ankle / human_height

    ankle_joints = [g.joints[i] for i in g.feet]
    zp = np.concatenate([J[planted[:, f], ankle_joints[f], 2] for f in range(len(g.feet))])
    if zp.size:
        z_ankle = float(np.median(zp))
    else:
        z_ankle = float(np.percentile(J[:, ankle_joints, 2].min(axis=1), 5.0))

    # --- anchors, parents first
    P = np.zeros((T, A, 3))
    R = np.zeros((T, A, 3, 3))
    for a in range(A):
        j = g.joints[a]
        R[:, a] = Rb[:, j] @ g.R_B_link[a]
        if g.kinds[a] == "root":
            xy0 = J[0, j, :2]
            P[:, a, :2] = xy0 + s * (J[:, j, :2] - xy0)
            P[:, a, 2] = g.ankle_height + s * (J[:, j, 2] - z_ankle)
        elif g.kinds[a] == "rigid":
            p = g.parents[a]
            P[:, a] = P[:, p] + np.einsum("tij,j->ti", R[:, p], g.offsets[a])
        else:
            p = g.parents[a]
            d = _unit(J[:, j] - J[:, g.joints[p]])
            P[:, a] = P[:, p] + g.lengths[a] * d

    # --- feet: no target below the floor; held while planted; blended around phases
    for f, a in enumerate(g.feet):
        P[:, a, 2] = np.maximum(P[:, a, 2], g.ankle_height)
        free_p = P[:, a].copy()
        free_q = matrix_to_quat(R[:, a])
        mask = planted[:, f]
        edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
        for s0, e0 in zip(np.where(edges == 1)[0], np.where(edges == -1)[0]):
            hold_p = np.array([free_p[s0, 0], free_p[s0, 1], g.ankle_height])
            hold_R = _heading_only(R[s0, a])
            P[s0:e0, a] = hold_p
            R[s0:e0, a] = hold_R
            hold_q = matrix_to_quat(hold_R)
            for k in range(1, blend_frames + 1):
                w = k / (blend_frames + 1.0)  # weight of the free target
                for t in (s0 - k, e0 - 1 + k):
                    if 0 <= t < T and not mask[t]:
                        P[t, a] = (1.0 - w) * hold_p + w * free_p[t]
                        R[t, a] = quat_to_matrix(quat_slerp(hold_q, free_q[t], w))
    return RobotTargets(anchor_names=g.anchor_names, positions=P, rotations=R, planted=planted,
                        scale=float(s), human_ankle_planted_z=z_ankle)
