"""Ground-truth body motion for synthetic sessions: from mocap (BVH) or from procedural motion.

A `GroundTruthMotion` is what a synthetic take is made from and what it is scored against: per
frame at a fixed rate, the SMPL 22-joint global bone rotations `R_world_B` (T, 22, 3, 3) and joint
positions `joints_world` (T, 22, 3) metres in a Z-up world, the floor height, the skeleton
(bone lengths, `T_head_cpf`) and which joints are scored.

Sources:
- `motion_from_bvh(path)`: `evaluation.skeleton_map.read_bvh_as_smpl` (any rig it knows). The
  floor is `skeleton_map.floor_height` (the level of the lowest foot-joint centres) minus
  `TOE_HEIGHT_M`, the toe joint's height above the sole (Bandai Namco's clips put their toe joints
  4.2 cm above their floor). Joints the rig lacks (`SmplMotion.synthesized_joints`) are not scored.
  The skeleton is `body.skeleton.skeleton_from_posed_joints` of the clip (offsets measured in
  the parent bone frames, so FK with the true rotations reproduces the mocap joints).
- `motion_from_procedural(kind, duration_s)`: `link.motion.ProceduralMotion` bone rotations mapped
  to the 22 SMPL joints (`procedural_bone_rotations`; spine1/2 and the neck slerped between
  pelvis, chest and head, the toe joints share the foot's rotation), positions by forward
  kinematics on `body.skeleton.default_skeleton(height_m)` and a root translation that plants
  the feet (`plant_feet`): the lower foot touches the floor and the stance foot hardly slides.
  An optional calibration segment before it is procedural squatting, cross-faded into the motion.

`prepend_calibration` adds a calibration segment before a (short) mocap clip: the clip's first
seconds played back and forth, ending where the clip starts, so the whole clip stays scored.
`hold_in_place` keeps the pelvis of a calibration segment on the spot (a walk becomes
walking on the spot in front of the camera), `turn_around` turns the subject round during it so
every tag faces the camera at some point. `transform_motion` moves a motion into another world
(the synthetic SLAM world) by a rigid transform.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import numpy.typing as npt

from roshi_engine.body import topology as smpl
from roshi_engine.body.skeleton import (ANKLE_HEIGHT_FRACTION, Skeleton, default_skeleton,
                                        rest_joints, skeleton_from_joints,
                                        skeleton_from_posed_joints)
from roshi_engine.errors import InputFileError
from roshi_engine.geometry.so3 import matrix_to_quat, quat_slerp, quat_to_matrix

__all__ = [
    "TOE_HEIGHT_M",
    "STANCE_SWITCH_M",
    "CALIBRATION_BLEND_S",
    "GroundTruthMotion",
    "motion_from_bvh",
    "procedural_bone_rotations",
    "plant_feet",
    "motion_from_procedural",
    "prepend_calibration",
    "hold_in_place",
    "turn_around",
    "transform_motion",
]

TOE_HEIGHT_M = 0.04
"""Height (m) of the mocap toe ("foot") joint centres above the sole:
floor = `skeleton_map.floor_height` - this."""
CALIBRATION_BLEND_S = 1.5
"""Cross-fade (s) from a procedural calibration segment into the motion."""
STANCE_SWITCH_M = 0.01
"""`plant_feet` switches the stance foot when the other foot is this much (m) lower."""

_FEET = {"left": (smpl.LEFT_ANKLE, smpl.LEFT_FOOT), "right": (smpl.RIGHT_ANKLE, smpl.RIGHT_FOOT)}


@dataclass(frozen=True)
class GroundTruthMotion:
    """Body motion on the SMPL 22-joint topology, sampled at `fps` (module docstring)."""

    fps: float
    """Frame rate (Hz); frame k is at k / fps seconds from the start."""
    R_world_B: np.ndarray
    """(T, 22, 3, 3) global bone rotations (SMPL convention), Z-up world."""
    joints_world: np.ndarray
    """(T, 22, 3) float64 joint positions, metres."""
    floor_z: float
    """Floor height (m, world z): the physical floor (foot joints sit a few cm above it)."""
    skeleton: Skeleton
    """Rest pose: bone lengths and T_head_cpf (the CPF in the head joint frame)."""
    scored_joints: np.ndarray
    """(22,) bool: joints whose positions are measured (scored by the metrics)."""
    source: str
    """"bvh:<path>" or "procedural:<kind>"."""
    calibration_frames: int = 0
    """The first frames that were added as a calibration segment (`prepend_calibration`)."""

    @property
    def num_frames(self) -> int:
        """T."""
        return int(self.joints_world.shape[0])

    @property
    def duration_s(self) -> float:
        """(T - 1) / fps."""
        return (self.num_frames - 1) / self.fps


# ---------------------------------------------------------------------------------------------
# mocap


def motion_from_bvh(path: str | Path, *, max_duration_s: float | None = None) -> GroundTruthMotion:
    """The BVH clip at `path` as ground truth (at most `max_duration_s` seconds of it).

    Raises `InputFileError` (one line) for a missing or malformed file or a clip of < 2 frames."""
    from roshi_engine.evaluation.skeleton_map import floor_height, read_bvh_as_smpl
    p = Path(path)
    if not p.is_file():
        raise InputFileError("no such mocap file (give a .bvh clip)", path=p)
    m = read_bvh_as_smpl(p)
    n = m.num_frames
    if max_duration_s is not None:
        n = min(n, int(np.floor(float(max_duration_s) * m.fps)) + 1)
    if n < 2:
        raise InputFileError(f"has {n} frame(s); a synthetic take needs at least 2", path=p,
                             field="MOTION")
    joints = np.asarray(m.joints_world[:n], np.float64)
    R_world_B = quat_to_matrix(np.asarray(m.R_world_B[:n], np.float64))
    scored = np.array([name not in m.synthesized_joints for name in smpl.JOINT_NAMES])
    # offsets in the parent bone frames (not template directions): FK with the true rotations
    # reproduces the mocap joints, so a perfect rotation estimate scores ~0 (not the rig mismatch)
    return GroundTruthMotion(
        fps=float(m.fps), R_world_B=R_world_B,
        joints_world=joints, floor_z=float(floor_height(m)) - TOE_HEIGHT_M,
        skeleton=skeleton_from_posed_joints(joints, R_world_B, source="fitted", symmetric=False),
        scored_joints=scored,
        source=f"bvh:{p}")


# ---------------------------------------------------------------------------------------------
# procedural


def procedural_bone_rotations(bones: dict[str, np.ndarray]) -> np.ndarray:
    """(T, 22, 3, 3) SMPL global bone rotations from `ProceduralMotion.bone_matrices` output
    (segment name → (T, 3, 3) R_W_B; the nine RoSHI segments plus head, chest, hands, feet and
    shoulders).

    pelvis, hips (thighs), knees (shins), ankles (feet), spine3 (chest), head, collars
    (shoulders), shoulders (upper arms), elbows (forearms), wrists (hands) are taken as they are;
    spine1 / spine2 are slerped 1/3 and 2/3 of the way from the pelvis to the chest, the neck
    halfway from the chest to the head; the toe joints (left/right_foot) have the ankle's
    rotation (no toe bend)."""
    direct = {
        smpl.PELVIS: "pelvis", smpl.LEFT_HIP: "left_thigh", smpl.RIGHT_HIP: "right_thigh",
        smpl.LEFT_KNEE: "left_shin", smpl.RIGHT_KNEE: "right_shin",
        smpl.LEFT_ANKLE: "left_foot", smpl.RIGHT_ANKLE: "right_foot",
        smpl.LEFT_FOOT: "left_foot", smpl.RIGHT_FOOT: "right_foot",
        smpl.SPINE3: "chest", smpl.HEAD: "head",
        smpl.LEFT_COLLAR: "left_shoulder", smpl.RIGHT_COLLAR: "right_shoulder",
        smpl.LEFT_SHOULDER: "left_upper_arm", smpl.RIGHT_SHOULDER: "right_upper_arm",
        smpl.LEFT_ELBOW: "left_forearm", smpl.RIGHT_ELBOW: "right_forearm",
        smpl.LEFT_WRIST: "left_hand", smpl.RIGHT_WRIST: "right_hand",
    }
    T = bones["pelvis"].shape[0]
    out = np.empty((T, smpl.NUM_JOINTS, 3, 3))
    for j, name in direct.items():
        out[:, j] = bones[name]
    q_pelvis, q_chest, q_head = (matrix_to_quat(bones[b]) for b in ("pelvis", "chest", "head"))
    for j, (qa, qb, f) in {smpl.SPINE1: (q_pelvis, q_chest, 1 / 3),
                           smpl.SPINE2: (q_pelvis, q_chest, 2 / 3),
                           smpl.NECK: (q_chest, q_head, 0.5)}.items():
        out[:, j] = quat_to_matrix(quat_slerp(qa, qb, np.full(T, f)))
    return out


def _foot_clearance(skeleton: Skeleton) -> tuple[float, float]:
    """(ankle, toe) joint heights above the sole in the rest pose (feet flat), metres."""
    P = rest_joints(skeleton)
    ankle = ANKLE_HEIGHT_FRACTION * skeleton.height_m
    return ankle, ankle + float(P[smpl.LEFT_FOOT, 1] - P[smpl.LEFT_ANKLE, 1])


def plant_feet(joints_rel: npt.ArrayLike, skeleton: Skeleton, floor_z: float = 0.0, *,
               smooth_frames: float = 1.0) -> np.ndarray:
    """(T, 3) root (pelvis) positions that plant the feet of a motion given root-relative.

    joints_rel: (T, 22, 3) joint positions with the pelvis at the origin (world orientation).
    Each foot's sole height is the lower of ankle − ankle clearance and toe − toe clearance
    (clearances from the skeleton's rest pose, feet flat). Height: the lower sole touches
    `floor_z`. Horizontal: the stance foot (the lower one; it changes when the other is
    `STANCE_SWITCH_M` lower) keeps its lowest joint fixed from frame to frame, so the body walks
    instead of sliding. Then the root path is smoothed by a Gaussian of `smooth_frames` frames
    (the hand-over between feet would otherwise jerk; at 30 fps this leaves a planted foot
    sliding ~6 cm/s median while walking, as much as the Bandai Namco mocap shows). The first
    frame's root is at x = y = 0."""
    from scipy.ndimage import gaussian_filter1d
    J = np.asarray(joints_rel, np.float64)
    c_ankle, c_toe = _foot_clearance(skeleton)
    soles = {}
    for side, (a, t) in _FEET.items():
        za, zt = J[:, a, 2] - c_ankle, J[:, t, 2] - c_toe
        soles[side] = (np.minimum(za, zt), np.where(za <= zt, a, t))
    low_l, low_r = soles["left"][0], soles["right"][0]
    root = np.zeros((J.shape[0], 3))
    root[:, 2] = floor_z - np.minimum(low_l, low_r)
    stance = "left" if low_l[0] <= low_r[0] else "right"
    for k in range(J.shape[0] - 1):
        other = "right" if stance == "left" else "left"
        if soles[other][0][k] < soles[stance][0][k] - STANCE_SWITCH_M:
            stance = other
        c = soles[stance][1][k]
        root[k + 1, :2] = root[k, :2] - (J[k + 1, c, :2] - J[k, c, :2])
    if smooth_frames > 0 and J.shape[0] > 1:
        root = gaussian_filter1d(root, smooth_frames, axis=0, mode="nearest")
        root[:, :2] -= root[0, :2]
    return root


def _procedural_rotations(kind: str, t: np.ndarray, seed: int, height_m: float) -> np.ndarray:
    from roshi_engine.link.motion import ProceduralMotion
    pm = ProceduralMotion(kind, seed=seed, height_m=height_m)  # type: ignore[arg-type]
    return procedural_bone_rotations(pm.bone_matrices(t))


def _blend(R_a: np.ndarray, R_b: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(T, 22, 3, 3) poses slerped from `R_a` to `R_b` by weights `w` (T,), joint by joint in
    local rotations (root included)."""
    from roshi_engine.body.fk import global_to_local, local_to_global  # (imports torch: lazily)
    qa = matrix_to_quat(np.concatenate([R_a[:, :1], global_to_local(R_a)[1]], axis=1))
    qb = matrix_to_quat(np.concatenate([R_b[:, :1], global_to_local(R_b)[1]], axis=1))
    q = quat_slerp(qa, qb, np.broadcast_to(w[:, None], qa.shape[:2]))
    R = quat_to_matrix(q)
    return local_to_global(R[:, 0], R[:, 1:])


def motion_from_procedural(kind: str, duration_s: float, *, seed: int = 0,
                           height_m: float = 1.75, fps: float = 30.0,
                           calibration_s: float = 0.0, calibration_kind: str = "squat"
                           ) -> GroundTruthMotion:
    """`ProceduralMotion(kind, seed, height_m)` for `duration_s` seconds at `fps` as ground truth
    (module docstring): floor at z = 0, every joint scored.

    With `calibration_s` > 0 the motion starts that many seconds earlier with a calibration
    segment of `calibration_kind` motion (default squats: arms and legs sweep through many
    orientations), cross-faded into `kind` over its last `CALIBRATION_BLEND_S` seconds;
    `calibration_frames` counts its frames. Procedural time 0 is the end of that segment."""
    from roshi_engine.body.fk import fk_numpy, global_to_local  # (imports torch: lazily)
    if duration_s <= 0 or fps <= 0 or calibration_s < 0:
        raise ValueError("duration_s and fps must be > 0, calibration_s >= 0")
    n_c = int(round(calibration_s * fps))
    n = n_c + int(np.floor(duration_s * fps)) + 1
    t = (np.arange(n) - n_c) / fps
    R_world_B = _procedural_rotations(kind, t, seed, height_m)
    if n_c and calibration_kind != kind:
        R_cal = _procedural_rotations(calibration_kind, t, seed, height_m)
        blend = min(CALIBRATION_BLEND_S, n_c / fps)
        u = np.clip((t + blend) / blend, 0.0, 1.0)
        R_world_B = _blend(R_cal, R_world_B, u * u * (3.0 - 2.0 * u))
    sk = default_skeleton(height_m)
    R_root, R_local = global_to_local(R_world_B)
    joints_rel, _ = fk_numpy(R_root, np.zeros((n, 3)), R_local, sk.offsets_m)
    root = plant_feet(joints_rel, sk, 0.0, smooth_frames=fps / 30.0)
    return GroundTruthMotion(fps=float(fps), R_world_B=R_world_B,
                             joints_world=joints_rel + root[:, None, :], floor_z=0.0,
                             skeleton=sk, scored_joints=np.ones(smpl.NUM_JOINTS, bool),
                             source=f"procedural:{kind}", calibration_frames=n_c)


# ---------------------------------------------------------------------------------------------
# calibration segment, world change


def _bounce(k: np.ndarray, n: int) -> np.ndarray:
    """Frame of step k of a walk back and forth over frames 0..n-1 (0, 1, .., n-1, n-2, ..)."""
    if n < 2:
        return np.zeros_like(k)
    period = 2 * (n - 1)
    r = np.mod(k, period)
    return np.where(r < n, r, period - r)


def prepend_calibration(motion: GroundTruthMotion, seconds: float) -> GroundTruthMotion:
    """`motion` preceded by a calibration segment of `seconds` (rounded to frames): the clip's
    own frames played back and forth, ending at frame 1 so that frame 0 of the clip follows; the
    returned motion's `calibration_frames` counts the added frames."""
    n_c = int(round(float(seconds) * motion.fps))
    if n_c <= 0:
        return motion
    idx = _bounce(np.arange(1, n_c + 1), motion.num_frames)[::-1]
    R = np.concatenate([motion.R_world_B[idx], motion.R_world_B])
    J = np.concatenate([motion.joints_world[idx], motion.joints_world])
    return replace(motion, R_world_B=R, joints_world=J,
                   calibration_frames=motion.calibration_frames + n_c)


def hold_in_place(motion: GroundTruthMotion, n_frames: int) -> GroundTruthMotion:
    """`motion` with the first `n_frames` frames moved horizontally so the pelvis stays where it
    is at frame `n_frames` (the body keeps moving its limbs, e.g. walks on the spot): a
    calibration segment in front of a still camera."""
    n = int(min(max(n_frames, 0), motion.num_frames - 1))
    if n == 0:
        return motion
    J = motion.joints_world.copy()
    shift = J[:n, smpl.PELVIS, :2] - J[n, smpl.PELVIS, :2]
    J[:n, :, :2] -= shift[:, None, :]
    return replace(motion, joints_world=J)


def turn_around(motion: GroundTruthMotion, n_frames: int, turns: float = 1.0
                ) -> GroundTruthMotion:
    """`motion` whose first `n_frames` frames are turned about the vertical through each frame's
    pelvis by yaw(2π turns (1 − s(k / n_frames))), s the smoothstep: the subject turns round
    `turns` times on the spot during a calibration segment (so every tag faces the camera at some
    point) and arrives, without a jerk, in the pose of frame `n_frames`. Whole turns leave frame 0
    as it was."""
    n = int(min(max(n_frames, 0), motion.num_frames - 1))
    if n == 0 or turns == 0:
        return motion
    u = np.arange(n) / n
    theta = 2.0 * np.pi * float(turns) * (1.0 - u * u * (3.0 - 2.0 * u))
    c, s = np.cos(theta), np.sin(theta)
    Rz = np.zeros((n, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    J = motion.joints_world.copy()
    R = motion.R_world_B.copy()
    centre = J[:n, smpl.PELVIS:smpl.PELVIS + 1].copy()
    centre[..., 2] = 0.0
    J[:n] = np.einsum("kij,kmj->kmi", Rz, J[:n] - centre) + centre
    R[:n] = Rz[:, None] @ R[:n]
    return replace(motion, joints_world=J, R_world_B=R)


def transform_motion(motion: GroundTruthMotion, R_new_old: npt.ArrayLike,
                     t_new_old: npt.ArrayLike) -> GroundTruthMotion:
    """`motion` in another world: p_new = R_new_old p_old + t_new_old, R_new_B = R_new_old R_old_B.
    R_new_old must keep Z up (a yaw) for the floor height to stay meaningful."""
    R = np.asarray(R_new_old, np.float64).reshape(3, 3)
    t = np.asarray(t_new_old, np.float64).reshape(3)
    return replace(motion, R_world_B=R @ motion.R_world_B,
                   joints_world=motion.joints_world @ R.T + t,
                   floor_z=float(motion.floor_z + t[2]))
