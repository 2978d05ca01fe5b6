"""The pose stage: IMU bone orientations + the head (CPF) trajectory -> body motion (SLAM world).

Modules:
- `inputs`: `load_pose_inputs(session)` -> `PoseInputs` (calibrated bone orientations of the nine
  tracked segments in the SLAM world, the head trajectory and floor on one 30 Hz UTC grid).
- `result`: `PoseResult` and its files (`<session>/pose/<method>/pose.npz` + `provenance.json`).
- `methods`: the method registry (`run_method(name, inputs, config)`, `METHOD_NAMES`,
  `MethodConfig`); `methods.imu_baselines` holds "imu-naive" and "imu-root".
- `process`: `process_sessions(paths, method, config)`, the batch queue behind `roshi process`.
- `prior`: the motion prior (denoiser, checkpoints), used by the diffusion methods.

Names are imported lazily (`from roshi_engine.pose import load_pose_inputs` works) so that importing
the package does not pull in torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "PoseInputs": "roshi_engine.pose.inputs",
    "load_pose_inputs": "roshi_engine.pose.inputs",
    "PoseResult": "roshi_engine.pose.result",
    "save_pose_result": "roshi_engine.pose.result",
    "load_pose_result": "roshi_engine.pose.result",
    "METHOD_NAMES": "roshi_engine.pose.methods",
    "MethodConfig": "roshi_engine.pose.methods",
    "run_method": "roshi_engine.pose.methods",
    "process_sessions": "roshi_engine.pose.process",
    "ProcessOutcome": "roshi_engine.pose.process",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'roshi_engine.pose' has no attribute {name!r}")
