"""Robot retargeting: human body motion (SMPL 22 joints, Z-up world) -> robot joint motion.

Modules (docs/retarget.md):
- `robots`: the table of robots (anchors: which robot body follows which SMPL joint, task costs,
  T-pose, speed limits, collision pairs); Unitree G1 29-DoF first.
- `model`: finding (`--robot-model`, `$MENAGERIE_ROOT`, the mujoco_menagerie package) and
  compiling the robot's MJCF.
- `targets`: per-limb scaling of the human motion to robot-sized targets; foot contacts held.
- `ik`: per-frame differential IK (mink tasks and limits, daqp) -> `RetargetResult`;
  `retarget_motion(joints_world, R_world_B, contacts, fps, robot)`.
- `report`: the robot-readiness report (limits, speeds, skating, penetration, self-collisions,
  tracking residuals; pass/fail per segment); `load_readiness_report(session, robot)`.
- `io`: the tracker CSV (LAFAN1-style G1 layout) and `motion.npz`.
- `pipeline`: `retarget_session` behind `roshi retarget`.
"""

from __future__ import annotations

from roshi_engine.export.retarget.ik import RetargetConfig, RetargetResult, retarget_motion
from roshi_engine.export.retarget.model import RobotModel, load_robot_model
from roshi_engine.export.retarget.pipeline import RetargetOutcome, retarget_session
from roshi_engine.export.retarget.report import load_readiness_report, readiness_report
from roshi_engine.export.retarget.robots import ROBOT_NAMES, ROBOTS, RobotSpec, get_robot

__all__ = [
    "RetargetConfig",
    "RetargetResult",
    "retarget_motion",
    "RobotModel",
    "load_robot_model",
    "RetargetOutcome",
    "retarget_session",
    "load_readiness_report",
    "readiness_report",
    "ROBOT_NAMES",
    "ROBOTS",
    "RobotSpec",
    "get_robot",
]
