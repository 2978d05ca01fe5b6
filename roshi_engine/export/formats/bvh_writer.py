"""BVH (Biovision hierarchy) export of the body motion (`roshi export S --format bvh --out F.bvh`).

Layout (what Blender, MotionBuilder and roshi's own `evaluation.bvh.read_bvh` read):
- Y up, centimetres. The file frame is the world turned so that world +Z (up) is file +Y and
  world +Y is file -Z: `p_file = R_yup_zup @ p_world`, `R_yup_zup` = -90 deg about x
  (`evaluation.bvh.R_zup_file("y")` maps back).
- One ROOT `pelvis` and the 21 other SMPL joints (`topology.JOINT_NAMES`) nested as in SMPL's
  tree, written depth first (so file order is not SMPL order; match joints by name). OFFSETs are
  the skeleton's rest-pose offsets (`offsets_m`, the T-pose in the canonical body frame x left,
  y up, z forward, which is also the file frame at rest), in cm; the root OFFSET is zero.
- An End Site on each leaf (feet, head, wrists) along the T-pose bone direction, for display
  only (0.5 x the foot bone, 2 x the neck-head bone, 0.35 x the forearm).
- CHANNELS: root `Xposition Yposition Zposition Zrotation Xrotation Yrotation`, every other joint
  `Zrotation Xrotation Yrotation`: `R = Rz(z) @ Rx(x) @ Ry(y)` (intrinsic, degrees), angles
  unwrapped over time so they do not jump by 360 deg. Local rotations are the SMPL ones (rest
  pose = identity, so the BVH rest pose is the SMPL T-pose facing file +Z); the root rotation is
  `R_yup_zup @ R_world_B[0]`, the root position the pelvis joint `R_yup_zup @ p_world * 100`.
- MOTION: `Frames:` T, `Frame Time:` 1 / fps (s), one line per frame, 6 decimals. Frames the pose
  method did not solve hold the previous valid frame (BVH cannot mark missing frames).

FK of the file therefore reproduces `joints_world` (after `to_z_up`) to the skeleton's accuracy.
"""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from roshi_engine.body.topology import (CHILDREN, HEAD, JOINT_NAMES, LEFT_FOOT, LEFT_WRIST,
                                        RIGHT_FOOT, RIGHT_WRIST, TPOSE_BONE_DIRECTIONS)
from roshi_engine.export.formats.motion import BodyMotion, filled_motion
from roshi_engine.geometry.so3 import quat_multiply, quat_wxyz_to_xyzw

__all__ = ["Q_YUP_ZUP", "R_YUP_ZUP", "ROTATION_ORDER", "bvh_text", "write_bvh", "file_order",
           "export_bvh"]

_S = float(np.sqrt(0.5))
Q_YUP_ZUP = np.array([_S, -_S, 0.0, 0.0])
"""wxyz: -90 deg about x, world (Z up) -> BVH file (Y up)."""
R_YUP_ZUP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""The same as a matrix: world z -> file y, world y -> file -z."""
ROTATION_ORDER = "ZXY"
"""Rotation channel order (intrinsic): R = Rz @ Rx @ Ry."""
CM_PER_M = 100.0

_END_SITE_SCALE = {LEFT_FOOT: 0.5, RIGHT_FOOT: 0.5, HEAD: 2.0, LEFT_WRIST: 0.35,
                   RIGHT_WRIST: 0.35}


def file_order() -> list[int]:
    """SMPL joint indices in the order the BVH lists them (depth first from the pelvis)."""
    order: list[int] = []

    def visit(j: int) -> None:
        order.append(j)
        for c in CHILDREN[j]:
            visit(c)

    visit(0)
    return order


def _end_site(j: int, offsets_m: np.ndarray) -> np.ndarray:
    """End Site offset (m) of leaf joint j: its T-pose direction times a display length."""
    ref = np.linalg.norm(offsets_m[j])  # the bone into j: forearm, ankle -> foot, neck -> head
    return TPOSE_BONE_DIRECTIONS[j] * _END_SITE_SCALE[j] * ref


def _hierarchy(offsets_m: np.ndarray) -> list[str]:
    lines = ["HIERARCHY"]

    def fmt(v: np.ndarray) -> str:
        return " ".join(f"{x:.6f}" for x in np.asarray(v) * CM_PER_M)

    def visit(j: int, depth: int) -> None:
        ind = "\t" * depth
        if j == 0:
            lines.append(f"ROOT {JOINT_NAMES[j]}")
            lines.append("{")
            lines.append(f"\tOFFSET {fmt(np.zeros(3))}")
            lines.append("\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{ind}JOINT {JOINT_NAMES[j]}")
            lines.append(f"{ind}{{")
            lines.append(f"{ind}\tOFFSET {fmt(offsets_m[j])}")
            lines.append(f"{ind}\tCHANNELS 3 Zrotation Xrotation Yrotation")
        for c in CHILDREN[j]:
            visit(c, depth + 1)
        if not CHILDREN[j]:
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t{{")
            lines.append(f"{ind}\t\tOFFSET {fmt(_end_site(j, offsets_m))}")
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    visit(0, 0)
    return lines


def _euler_deg(q_wxyz: np.ndarray) -> np.ndarray:
    """(T, J, 4) wxyz -> (T, J, 3) degrees [z, x, y] with R = Rz Rx Ry, unwrapped over T."""
    T, J = q_wxyz.shape[:2]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: still an exact rotation
        e = Rotation.from_quat(quat_wxyz_to_xyzw(q_wxyz.reshape(-1, 4))).as_euler(
            ROTATION_ORDER, degrees=True)
    return np.unwrap(e.reshape(T, J, 3), period=360.0, axis=0)


def bvh_text(motion: BodyMotion) -> str:
    """The whole BVH file for `motion` (module docstring)."""
    m = filled_motion(motion)
    order = file_order()
    T = len(m)
    q_local = np.empty((T, len(order), 4))
    q_local[:, 0] = quat_multiply(Q_YUP_ZUP, m.T_world_root[:, :4])
    for k, j in enumerate(order[1:], start=1):
        q_local[:, k] = m.body_quats[:, j - 1]
    angles = _euler_deg(q_local)                                 # (T, 22, 3)
    root_cm = m.T_world_root[:, 4:] @ R_YUP_ZUP.T * CM_PER_M
    values = np.concatenate([root_cm, angles.reshape(T, -1)], axis=1)
    lines = _hierarchy(m.offsets_m)
    lines += ["MOTION", f"Frames: {T}", f"Frame Time: {1.0 / m.fps:.8f}"]
    buf = io.StringIO()
    np.savetxt(buf, values, fmt="%.6f", delimiter=" ")
    return "\n".join(lines) + "\n" + buf.getvalue()


def write_bvh(motion: BodyMotion, out: str | Path) -> Path:
    """Write `motion` as a BVH file at `out` (atomically: `<out>.tmp`, then rename)."""
    out = Path(out)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(bvh_text(motion), encoding="ascii")
    os.replace(tmp, out)
    return out


def export_bvh(session_dir: str | Path, out: str | Path, *, fps: float | None = 30.0,
               method: str | None = None, **options: Any) -> Path:
    """`roshi export SESSION --format bvh`: the session's pose result as BVH."""
    from roshi_engine.export.formats.session_io import prepare_out, reject_options, session_motion
    reject_options(options, "bvh")
    return write_bvh(session_motion(session_dir, method=method, fps=fps), prepare_out(out))
