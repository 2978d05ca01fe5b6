"""Synthetic pose-stage takes: a known walking/standing motion, its IMU bones and head trajectory.

Used by the roshi-opt tests and `bench/pose_opt_speed.py` (and by anyone who wants to try a pose
method without a suit). The motion is procedural and smooth: bouts of marching on the spot
(hip/knee/ankle lifts, arm swing, spine counter-rotation) alternating with standing spells (an arm
raise), a slowly turning heading, the head looking around. The root translation is built so the
stance foot does not slide (each frame the foot joint lowest relative to its standing height is
held in place and touches the floor). From the true motion (`body.fk`):

- `R_world_B` of the nine tracked segments, each times a white noise rotation (`imu_noise_deg`,
  per axis), plus rare outliers (`outlier_fraction` of the bone samples turned by `outlier_deg`
  about a random axis) and, with `gaps`, one second of the left forearm missing;
- the CPF pose (`body.fk.cpf_pose`) with white position (`head_pos_noise_m`) and rotation
  (`head_rot_noise_deg`) noise and, with `gaps`, half a second missing (NaN, head_valid False).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from roshi_engine.body.fk import cpf_pose, fk_numpy
from roshi_engine.body.skeleton import Skeleton, default_skeleton, pelvis_height_m, rest_joints
from roshi_engine.body.topology import (HEAD, LEFT_ANKLE, LEFT_COLLAR, LEFT_ELBOW, LEFT_FOOT,
                                        LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, LEFT_WRIST, NECK,
                                        NUM_JOINTS, RIGHT_ANKLE, RIGHT_COLLAR, RIGHT_ELBOW,
                                        RIGHT_FOOT, RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER,
                                        RIGHT_WRIST, SPINE1, SPINE2, SPINE3)
from roshi_engine.geometry.so3 import matrix_to_quat, quat_multiply, so3_exp
from roshi_engine.pose.inputs import SEGMENT_JOINTS, PoseInputs

__all__ = ["SyntheticPoseTake", "synthetic_pose_take"]

_FEET = (LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT)
# world <- body rest frame facing world +X: body x (left) = +Y, body y (up) = +Z, body z = +X
_R_W_C0 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class SyntheticPoseTake:
    """A synthetic take: the noisy method inputs and the true motion on the same grid."""

    inputs: PoseInputs
    """What a pose method sees (noisy bones and head, gaps)."""
    R_world_root: np.ndarray
    """(T, 3, 3) true pelvis orientation."""
    t_world_root: np.ndarray
    """(T, 3) true pelvis position (m)."""
    R_local: np.ndarray
    """(T, 21, 3, 3) true local rotations of joints 1..21."""
    joints_world: np.ndarray
    """(T, 22, 3) true joint positions (m)."""
    R_world_B: np.ndarray
    """(T, 22, 3, 3) true global bone rotations."""


def _rx(a: np.ndarray) -> np.ndarray:
    return so3_exp(np.stack([a, 0 * a, 0 * a], -1))


def _ry(a: np.ndarray) -> np.ndarray:
    return so3_exp(np.stack([0 * a, a, 0 * a], -1))


def _rz(a: np.ndarray) -> np.ndarray:
    return so3_exp(np.stack([0 * a, 0 * a, a], -1))


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _envelope(t: np.ndarray, period_s: float = 12.0, walk_s: float = 8.0, fade_s: float = 1.0
              ) -> np.ndarray:
    """1 while walking, 0 while standing, smooth fades (walk first, after a fade-in)."""
    u = np.mod(t, period_s)
    return _smoothstep(u / fade_s) * _smoothstep((walk_s - u) / fade_s)


def _true_locals(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 21, 3, 3) local rotations and (T, 3, 3) root rotations of the motion at times t (s)."""
    T = t.size
    a = _envelope(t)
    b = (1.0 - a) * 0.5 * (1.0 - np.cos(2.0 * np.pi * t / 3.0))  # arm raise while standing
    phi = 2.0 * np.pi * 0.8 * t
    s, c = np.sin(phi), np.cos(phi)
    L = np.broadcast_to(np.eye(3), (T, NUM_JOINTS - 1, 3, 3)).copy()

    def put(j: int, R: np.ndarray) -> None:
        L[:, j - 1] = R

    sl, sr = np.maximum(s, 0.0), np.maximum(-s, 0.0)  # left / right leg swing (march in place)
    hip_l, hip_r = 0.04 + 0.6 * a * sl ** 1.5, 0.04 + 0.6 * a * sr ** 1.5
    knee_l, knee_r = 0.10 + 1.0 * a * sl, 0.10 + 1.0 * a * sr
    put(LEFT_HIP, _rx(-hip_l) @ _rz(0.04 + 0 * t))
    put(RIGHT_HIP, _rx(-hip_r) @ _rz(-0.04 + 0 * t))
    put(LEFT_KNEE, _rx(knee_l))
    put(RIGHT_KNEE, _rx(knee_r))
    put(LEFT_ANKLE, _rx(hip_l - knee_l))      # the foot stays level
    put(RIGHT_ANKLE, _rx(hip_r - knee_r))
    put(LEFT_FOOT, _rx(0.05 * a * c))
    put(RIGHT_FOOT, _rx(-0.05 * a * c))
    for j in (SPINE1, SPINE2, SPINE3):
        put(j, _ry(-0.05 * a * s) @ _rx(0.03 + 0.02 * np.sin(2.0 * np.pi * t / 9.0)))
    put(NECK, _ry(0.35 * np.sin(2.0 * np.pi * t / 7.0)) @ _rx(0.08 + 0 * t))
    put(HEAD, _rx(0.15 * np.sin(2.0 * np.pi * t / 5.0)) @ _rz(0.05 * np.sin(2.0 * np.pi * t / 4.0)))
    put(LEFT_COLLAR, _rz(0.05 * b))
    put(RIGHT_COLLAR, _rz(-0.02 + 0 * t))
    put(LEFT_SHOULDER, _rx(0.35 * a * s) @ _rz(-1.35 + 1.2 * b) @ _rx(0.2 + 0 * t))
    put(RIGHT_SHOULDER, _rx(-0.35 * a * s) @ _rz(1.35 + 0 * t) @ _rx(0.2 + 0 * t))
    put(LEFT_ELBOW, _ry(-(0.35 + 0.15 * a * (1.0 + s) + 0.9 * b)) @ _rx(0.3 + 0 * t))
    put(RIGHT_ELBOW, _ry(0.35 + 0.15 * a * (1.0 - s)) @ _rx(-0.3 + 0 * t))
    put(LEFT_WRIST, _rz(-0.1 + 0.1 * b))
    put(RIGHT_WRIST, _rz(0.1 + 0 * t))
    heading = 0.6 * np.sin(2.0 * np.pi * t / 20.0) + 0.02 * t
    R_root = (_rz(heading) @ _R_W_C0 @ _rx(0.03 + 0.02 * np.sin(2.0 * phi))
              @ _ry(0.06 * a * s))
    return L, R_root


def _plant_root(J_rel: np.ndarray, rest_heights: np.ndarray, floor_z: float,
                start_xy: np.ndarray) -> np.ndarray:
    """(T, 3) root positions: the foot joint lowest relative to its standing height is on the
    floor and does not move horizontally from the previous frame."""
    T = J_rel.shape[0]
    t = np.zeros((T, 3))
    t[0, :2] = start_xy
    deficit = rest_heights[None, :] - J_rel[:, list(_FEET), 2]
    lowest = np.argmax(deficit, axis=1)
    for i in range(1, T):
        k = _FEET[lowest[i]]
        t[i, :2] = t[i - 1, :2] + J_rel[i - 1, k, :2] - J_rel[i, k, :2]
    t[:, 2] = floor_z + deficit.max(axis=1)
    return t


def synthetic_pose_take(seconds: float = 10.0, fps: float = 30.0, seed: int = 0, *,
                        skeleton: Skeleton | None = None, floor_z: float = 0.1,
                        imu_noise_deg: float = 3.0, outlier_fraction: float = 0.01,
                        outlier_deg: float = 30.0, head_pos_noise_m: float = 0.005,
                        head_rot_noise_deg: float = 1.0, gaps: bool = True,
                        t0_ns: int = 1_700_000_000_000_000_000) -> SyntheticPoseTake:
    """A synthetic take of `seconds` at `fps` (module docstring); noise is seeded by `seed`."""
    rng = np.random.default_rng(seed)
    sk = skeleton or default_skeleton(1.75)
    T = max(1, int(round(seconds * fps)))
    t = np.arange(T) / fps
    L, R_root = _true_locals(t)
    J_rel, G = fk_numpy(R_root, np.zeros((T, 3)), L, sk.offsets_m)
    rest_heights = pelvis_height_m(sk) + rest_joints(sk)[list(_FEET), 1]
    t_root = _plant_root(J_rel, rest_heights, floor_z, np.array([1.0, -2.0]))
    J = J_rel + t_root[:, None, :]

    # IMU bones
    seg = np.array(SEGMENT_JOINTS)
    sig = np.deg2rad(imu_noise_deg)
    noise = so3_exp(rng.normal(0.0, sig, (T, 9, 3)))
    R_imu = G[:, seg] @ noise
    n_out = int(round(outlier_fraction * T * 9))
    if n_out:
        idx = rng.choice(T * 9, n_out, replace=False)
        axis = rng.normal(size=(n_out, 3))
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        flat = R_imu.reshape(T * 9, 3, 3)
        flat[idx] = flat[idx] @ so3_exp(axis * np.deg2rad(outlier_deg))
    bone_valid = np.ones((T, 9), bool)
    # head
    T_cpf = cpf_pose(G, J, sk.T_head_cpf)
    T_cpf[:, :4] = quat_multiply(T_cpf[:, :4], matrix_to_quat(
        so3_exp(rng.normal(0.0, np.deg2rad(head_rot_noise_deg), (T, 3)))))
    T_cpf[:, 4:] += rng.normal(0.0, head_pos_noise_m, (T, 3))
    head_valid = np.ones(T, bool)
    if gaps and T > 4 * fps:
        g0 = int(0.55 * T)
        bone_valid[g0:g0 + int(fps), 3] = False           # left forearm: 1 s
        h0 = int(0.3 * T)
        head_valid[h0:h0 + int(0.5 * fps)] = False         # head: 0.5 s
    R_imu[~bone_valid] = np.nan
    T_cpf[~head_valid] = np.nan
    t_ns = t0_ns + np.round(np.arange(T) * 1e9 / fps).astype(np.int64)
    inputs = PoseInputs(t_ns=t_ns, R_world_B=R_imu, bone_valid=bone_valid, T_world_cpf=T_cpf,
                        head_valid=head_valid, floor_z=float(floor_z), R_world_Wp=np.eye(3),
                        calibration_versions=np.ones(T, np.int64), skeleton=sk, session_dir="",
                        info={"synthetic": {"seed": seed, "imu_noise_deg": imu_noise_deg,
                                            "outlier_fraction": outlier_fraction,
                                            "head_pos_noise_m": head_pos_noise_m,
                                            "head_rot_noise_deg": head_rot_noise_deg}})
    return SyntheticPoseTake(inputs=inputs, R_world_root=R_root, t_world_root=t_root, R_local=L,
                             joints_world=J, R_world_B=G)
