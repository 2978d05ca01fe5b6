"""The table of robots that human motion can be retargeted to: which robot body follows which
SMPL joint, how targets are scaled, and the robot's limits. Unitree G1 (29 DoF) first.

A robot is described by a `RobotSpec`. Its `anchors` form a tree (parents before children) that
turns the human's joints into robot-sized targets (see `roshi_engine.export.retarget.targets`):
- the root anchor (the robot's floating base) follows the human pelvis joint; its position is the
  human pelvis scaled by the leg-length ratio (horizontally about the take's first frame, and
  vertically above the floor);
- a "rigid" anchor sits at the robot's own offset from its parent anchor (measured on the robot in
  its `tpose`, in the parent anchor's frame), rotated by the parent's target orientation: hips on
  the pelvis, the torso on the pelvis, shoulders on the torso;
- a "limb" anchor sits at the robot's segment length (parent anchor to this anchor, measured in the
  `tpose`) along the human's bone direction (human parent joint to this human joint): knees,
  ankles, elbows, wrists. So each limb keeps the human's directions with the robot's lengths.

Orientation targets: the robot body of an anchor takes the human bone rotation of its joint,
`R_world_link = R_world_B[joint] @ R_B_link`, where `R_B_link` is fixed by one shared pose: the
human rest pose (SMPL T-pose, every bone frame = the canonical body frame x left, y up, z forward)
facing world +x is matched with the robot in its `tpose` (arms straight out sideways, palms down,
legs straight, feet flat) with the base at the identity.

`tasks` say which anchors the IK tracks and how hard (costs are per metre and per radian; the
objective is the sum of squared cost-weighted errors, as in mink). Feet get their own entries
(`feet`): during a contact the foot is held where it landed, flat on the floor.

Adding a robot: write a `RobotSpec` with its MJCF body and joint names and add it to `ROBOTS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from roshi_engine.body import topology as smpl

__all__ = [
    "Anchor",
    "KeypointTask",
    "FootSpec",
    "CollisionGroupPair",
    "RobotSpec",
    "UNITREE_G1",
    "ROBOTS",
    "ROBOT_NAMES",
    "get_robot",
]


@dataclass(frozen=True)
class Anchor:
    """One robot body that follows one human joint (module docstring for the kinds)."""

    name: str
    """Anchor name ("pelvis", "left_knee", ...), used by tasks and reports."""
    body: str
    """Robot body (MJCF `<body name>`) whose origin and frame follow the human joint."""
    joint: int
    """SMPL joint index (`roshi_engine.body.topology`) whose position/bone rotation it follows."""
    parent: str | None
    """Parent anchor (None for the root)."""
    kind: Literal["root", "rigid", "limb"]
    """How the target position is built from the parent (module docstring)."""


@dataclass(frozen=True)
class KeypointTask:
    """A frame task on an anchor's body: cost per metre of position error and per radian of
    orientation error (0 = not tracked)."""

    anchor: str
    position_cost: float
    orientation_cost: float


@dataclass(frozen=True)
class FootSpec:
    """A foot: its anchor (an ankle body) and the SMPL joints whose contacts plant it. Its sole is
    the ankle body's collision geometry (capsule end spheres, spheres, box corners): kept above
    the floor by the IK, and resting on it when the foot is planted flat."""

    anchor: str
    """Anchor of the ankle body (its origin is held during contacts)."""
    contact_joints: tuple[int, ...]
    """SMPL joints whose contact probability plants this foot (the ankle)."""


@dataclass(frozen=True)
class CollisionGroupPair:
    """Collision avoidance between the collision geoms of two groups of robot bodies (mink's
    CollisionAvoidanceLimit; geoms with contype = conaffinity = 0 are visual and skipped)."""

    name: str
    bodies_a: tuple[str, ...]
    bodies_b: tuple[str, ...]
    geoms_per_body: int = 0
    """Use only each body's this many largest collision geoms (0 = all), to keep the number of
    geom pairs (and the IK's cost) down where a body has many small geoms (the G1's feet)."""


@dataclass(frozen=True)
class RobotSpec:
    """Everything retargeting needs to know about one robot besides its MJCF."""

    name: str
    """Robot name on the command line (`--robot`)."""
    display_name: str
    num_joints: int
    """Actuated hinge joints after the floating base (29 for the G1 29-DoF)."""
    root_body: str
    """The floating-base body (its free joint's qpos[0:7] is the CSV root)."""
    menagerie_name: str
    """Folder/robot name in MuJoCo Menagerie."""
    model_files: tuple[str, ...]
    """Files to try, in order, inside a robot folder (`--robot-model DIR`,
    `$MENAGERIE_ROOT/<name>`): scenes with a floor first; a robot MJCF without a floor gets one
    added."""
    anchors: tuple[Anchor, ...]
    tasks: tuple[KeypointTask, ...]
    feet: tuple[FootSpec, ...]
    tpose: dict[str, float]
    """Joint angles (rad) that match the human T-pose (unlisted joints: 0)."""
    posture: dict[str, float]
    """Nominal joint angles (rad) for the posture regulariser (unlisted: 0)."""
    max_velocity: dict[str, float]
    """Joint speed limits (rad/s), from the manufacturer's URDF."""
    collision_pairs: tuple[CollisionGroupPair, ...]
    contact_cost: tuple[float, float] = (40.0, 1.0)
    """(position, orientation) cost of a planted foot (held in place; flat where the ankle's
    range allows: a low orientation cost lets a foot tilt in a stance wider than the ankle roll
    range allows instead of dragging it)."""
    posture_cost: float = 0.02
    """Cost per radian of deviation from `posture` (all joints)."""
    posture_joint_costs: dict[str, float] | None = None
    """Per-joint posture costs replacing `posture_cost` (e.g. wrists that no target pins)."""
    smoothness_cost: float = 0.05
    """Cost per radian of change from the previous frame's solution (all joints)."""
    source_note: str = ""

    def anchor(self, name: str) -> Anchor:
        """The anchor called `name` (KeyError if none)."""
        for a in self.anchors:
            if a.name == name:
                return a
        raise KeyError(name)

    @property
    def anchor_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.anchors)


def _g1_anchors() -> tuple[Anchor, ...]:
    a = [
        Anchor("pelvis", "pelvis", smpl.PELVIS, None, "root"),
        Anchor("torso", "torso_link", smpl.SPINE3, "pelvis", "rigid"),
    ]
    for side in ("left", "right"):
        S = side.upper()
        a += [
            Anchor(f"{side}_hip", f"{side}_hip_roll_link", getattr(smpl, f"{S}_HIP"), "pelvis",
                   "rigid"),
            Anchor(f"{side}_knee", f"{side}_knee_link", getattr(smpl, f"{S}_KNEE"), f"{side}_hip",
                   "limb"),
            Anchor(f"{side}_ankle", f"{side}_ankle_roll_link", getattr(smpl, f"{S}_ANKLE"),
                   f"{side}_knee", "limb"),
            Anchor(f"{side}_shoulder", f"{side}_shoulder_roll_link",
                   getattr(smpl, f"{S}_SHOULDER"), "torso", "rigid"),
            Anchor(f"{side}_elbow", f"{side}_elbow_link", getattr(smpl, f"{S}_ELBOW"),
                   f"{side}_shoulder", "limb"),
            Anchor(f"{side}_hand", f"{side}_wrist_yaw_link", getattr(smpl, f"{S}_WRIST"),
                   f"{side}_elbow", "limb"),
        ]
    # parents first: root, torso/hips, shoulders (on the torso), then limbs down each chain
    names = ["pelvis", "torso", "left_hip", "right_hip", "left_shoulder", "right_shoulder",
             "left_knee", "right_knee", "left_ankle", "right_ankle", "left_elbow", "right_elbow",
             "left_hand", "right_hand"]
    by_name = {x.name: x for x in a}
    return tuple(by_name[n] for n in names)


_G1_VELOCITY = {}
for _side in ("left", "right"):
    _G1_VELOCITY.update({
        f"{_side}_hip_pitch_joint": 32.0, f"{_side}_hip_roll_joint": 20.0,
        f"{_side}_hip_yaw_joint": 32.0, f"{_side}_knee_joint": 20.0,
        f"{_side}_ankle_pitch_joint": 37.0, f"{_side}_ankle_roll_joint": 37.0,
        f"{_side}_shoulder_pitch_joint": 37.0, f"{_side}_shoulder_roll_joint": 37.0,
        f"{_side}_shoulder_yaw_joint": 37.0, f"{_side}_elbow_joint": 37.0,
        f"{_side}_wrist_roll_joint": 37.0, f"{_side}_wrist_pitch_joint": 22.0,
        f"{_side}_wrist_yaw_joint": 22.0,
    })
_G1_VELOCITY.update({"waist_yaw_joint": 32.0, "waist_roll_joint": 37.0, "waist_pitch_joint": 37.0})

_G1_TPOSE = {
    # arms straight out sideways, palms down (solved once on the G1 29-DoF MJCF: upper arm and
    # forearm within 1° of +-y; tests/engine/test_retarget.py checks it)
    "left_shoulder_pitch_joint": 0.298, "left_shoulder_roll_joint": 1.533,
    "left_shoulder_yaw_joint": 0.372, "left_elbow_joint": 1.422, "left_wrist_roll_joint": -1.482,
    "right_shoulder_pitch_joint": 0.298, "right_shoulder_roll_joint": -1.533,
    "right_shoulder_yaw_joint": -0.372, "right_elbow_joint": 1.422,
    "right_wrist_roll_joint": 1.482,
}

_G1_POSTURE = {
    # a relaxed stance: arms down, elbows a little bent, knees soft
    "left_hip_pitch_joint": -0.1, "right_hip_pitch_joint": -0.1,
    "left_knee_joint": 0.2, "right_knee_joint": 0.2,
    "left_ankle_pitch_joint": -0.1, "right_ankle_pitch_joint": -0.1,
    "left_elbow_joint": 1.2, "right_elbow_joint": 1.2,
    "left_shoulder_roll_joint": 0.15, "right_shoulder_roll_joint": -0.15,
}

_LEFT_ARM = ("left_shoulder_yaw_link", "left_elbow_link", "left_wrist_yaw_link")
_RIGHT_ARM = ("right_shoulder_yaw_link", "right_elbow_link", "right_wrist_yaw_link")
_TRUNK = ("torso_link", "pelvis")
_LEFT_LEG = ("left_hip_roll_link", "left_knee_link", "left_ankle_roll_link")
_RIGHT_LEG = ("right_hip_roll_link", "right_knee_link", "right_ankle_roll_link")

UNITREE_G1 = RobotSpec(
    name="unitree_g1",
    display_name="Unitree G1 (29 DoF)",
    num_joints=29,
    root_body="pelvis",
    menagerie_name="unitree_g1",
    model_files=("scenes/scene_g1_29dof.xml", "scene_29dof.xml", "scene.xml", "g1_29dof.xml",
                 "g1.xml"),
    anchors=_g1_anchors(),
    tasks=(
        KeypointTask("pelvis", 2.0, 2.0),
        KeypointTask("torso", 0.0, 1.5),
        KeypointTask("left_knee", 1.0, 0.0),
        KeypointTask("right_knee", 1.0, 0.0),
        KeypointTask("left_ankle", 4.0, 0.5),
        KeypointTask("right_ankle", 4.0, 0.5),
        KeypointTask("left_elbow", 1.0, 0.0),
        KeypointTask("right_elbow", 1.0, 0.0),
        KeypointTask("left_hand", 2.0, 0.1),
        KeypointTask("right_hand", 2.0, 0.1),
    ),
    feet=(
        FootSpec("left_ankle", (smpl.LEFT_ANKLE,)),
        FootSpec("right_ankle", (smpl.RIGHT_ANKLE,)),
    ),
    tpose=_G1_TPOSE,
    posture=_G1_POSTURE,
    max_velocity=_G1_VELOCITY,
    posture_joint_costs={f"{side}_wrist_{axis}_joint": 0.08 for side in ("left", "right")
                         for axis in ("roll", "pitch", "yaw")},
    collision_pairs=(
        CollisionGroupPair("left_arm/trunk", _LEFT_ARM, _TRUNK),
        CollisionGroupPair("right_arm/trunk", _RIGHT_ARM, _TRUNK),
        CollisionGroupPair("left_arm/right_arm", _LEFT_ARM, _RIGHT_ARM),
        CollisionGroupPair("left_leg/right_leg", _LEFT_LEG, _RIGHT_LEG, geoms_per_body=3),
        CollisionGroupPair("left_arm/left_leg", _LEFT_ARM[1:], _LEFT_LEG[:2]),
        CollisionGroupPair("right_arm/right_leg", _RIGHT_ARM[1:], _RIGHT_LEG[:2]),
        CollisionGroupPair("pelvis/thighs", ("pelvis",), (_LEFT_LEG[0], _RIGHT_LEG[0])),
        CollisionGroupPair("left_forearm/left_hand", ("left_elbow_link",),
                           ("left_wrist_yaw_link",)),
        CollisionGroupPair("right_forearm/right_hand", ("right_elbow_link",),
                           ("right_wrist_yaw_link",)),
    ),
    source_note="Unitree G1 29-DoF MJCF (MuJoCo Menagerie unitree_g1, or the holosoma "
                "g1_29dof.xml); speed limits from Unitree's g1_29dof URDF",
)

ROBOTS: dict[str, RobotSpec] = {UNITREE_G1.name: UNITREE_G1}
"""Robots by `--robot` name."""
ROBOT_NAMES: tuple[str, ...] = tuple(ROBOTS)


def get_robot(name: str) -> RobotSpec:
    """The `RobotSpec` for `name` (a `RoshiError` naming the known robots otherwise)."""
    from roshi_engine.errors import RoshiError

    try:
        return ROBOTS[name]
    except KeyError:
        raise RoshiError(f"unknown robot {name!r}; known: {', '.join(ROBOT_NAMES)}",
                         field="--robot") from None

