"""Optimisation-based retargeting: per-frame differential IK with MuJoCo + mink, solved by daqp.

For every frame the robot configuration q (MuJoCo qpos: base position, base wxyz quaternion, the
hinge joints in MJCF order) is moved towards the frame's targets (`targets.build_targets`) by a
few Gauss-Newton steps warm-started from the previous frame's solution. Each step is the
quadratic program of mink's differential IK in the displacement dq of one step:

    min_dq  sum_tasks |cost * (J dq + gain * e)|^2 + damping |dq|^2
    s.t.    lb <= dq <= ub,   G dq <= h

solved with daqp (box bounds as daqp's simple bounds).

Tasks (mink `Task`s, combined through their weighted residuals as mink does): `KeypointsTask`,
one vectorised frame task over all tracked anchors (`RobotSpec.tasks`: pelvis, torso, knees,
ankles, elbows, hands; position error in metres and orientation error log(R R_target^T) in
radians, each scaled by its cost; a planted foot's cost is raised to `RobotSpec.contact_cost`);
mink `PostureTask`s towards the nominal stance (`RobotSpec.posture_cost`) and towards the previous
frame's joints (`RobotSpec.smoothness_cost`, temporal smoothness).

Limits: the joint ranges (as mink's `ConfigurationLimit`: each step may cover 95 % of the
distance to a limit) and the per-frame joint speed limit (over all steps of a frame,
|q - q_prev| <= v_max / fps) as box bounds; the robot's limited fixed tendons (`TendonLimit`: the
G1's coupled ankle pitch/roll ranges); the robot's collision geometry (capsule end spheres,
spheres, box corners of every body) kept on or above the floor (`FloorLimit`: no ground
penetration); mink's `CollisionAvoidanceLimit` between the robot's body groups
(`RobotSpec.collision_pairs`) as `CollisionLimit` (evaluated per step in displacement units, and
pushing penetrating pairs apart).

The first frame starts from the nominal stance at the pelvis target and takes `init_iterations`
steps of at most `init_step_rad` per joint, without the speed limit. A step whose QP has no
solution is retried without the collision limit, else skipped (counted in
`RetargetResult.qp_failures`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import mink
import mujoco
import numpy as np

from roshi_engine.export.retarget.model import RobotModel, load_robot_model
from roshi_engine.export.retarget.robots import RobotSpec, get_robot
from roshi_engine.export.retarget.targets import (R_WORLD_HUMAN_REST, RobotGeometry, RobotTargets,
                                                  build_targets)
from roshi_engine.geometry.so3 import matrix_to_quat, quat_to_matrix, so3_log

__all__ = [
    "RetargetConfig",
    "RetargetResult",
    "KeypointsTask",
    "CollisionLimit",
    "FloorLimit",
    "body_spheres",
    "TendonLimit",
    "robot_qpos",
    "robot_geometry",
    "RetargetSolver",
    "retarget_motion",
]

_BIG = 1e30  # daqp's "no bound"


@dataclass(frozen=True)
class RetargetConfig:
    """Solver settings (the robot's task costs live in its `RobotSpec`)."""

    iterations: int = 2
    """IK steps per frame after the first (warm-started from the previous frame)."""
    init_iterations: int = 60
    """IK steps for the first frame."""
    init_step_rad: float = 0.1
    """Largest joint change of one step while solving the first frame (so that collision limits
    catch the arms on the way from the nominal stance)."""
    damping: float = 1e-3
    """Levenberg-Marquardt damping on every dof."""
    solver: str = "daqp"
    """QP solver: "daqp" (called directly) or another qpsolvers name."""
    contact_threshold: float = 0.5
    """Contact probability above which a foot is planted."""
    min_contact_frames: int = 3
    max_gap_frames: int = 2
    blend_s: float = 0.1
    """Seconds over which a foot target blends into and out of a planted phase."""
    joint_limit_gain: float = 0.95
    """Fraction of the distance to a joint limit one step may cover (mink's default)."""
    velocity_limits: bool = True
    tendon_limits: bool = True
    floor_limit: bool = True
    collision_avoidance: bool = True
    collision_min_distance_m: float = 0.005
    """Smallest gap kept between the geoms of a collision pair (m)."""
    collision_detection_distance_m: float = 0.06
    """Geom pairs closer than this are constrained (m)."""

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """A retargeted take."""

    robot: str
    """Robot name (`robots.ROBOTS`)."""
    qpos: np.ndarray
    """(T, 7 + n) MuJoCo qpos per frame: base xyz (m), base wxyz quaternion, joints (rad) in
    `joint_names` order."""
    joint_names: tuple[str, ...]
    fps: float
    t_ns: np.ndarray
    """(T,) int64 frame times (UTC ns for a session; from 0 otherwise)."""
    targets: RobotTargets
    anchor_positions: np.ndarray
    """(T, A, 3) achieved anchor body positions (world, m)."""
    anchor_rotations: np.ndarray
    """(T, A, 3, 3) achieved anchor body rotations."""
    model: RobotModel
    config: RetargetConfig
    solve_s: float
    """Wall time of the IK (s)."""
    qp_failures: int = 0
    """Steps whose QP had no solution (module docstring)."""
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])


# ---------------------------------------------------------------------------------------------
# tasks and limits


def _rotvec_of_matrices(M: np.ndarray) -> np.ndarray:
    """(K, 3) rotation vectors of (K, 3, 3) rotations: atan2(|v|, c) v/|v| with v the skew part
    and c = (trace - 1) / 2; rotations within 8° of a half turn go through `so3_log`."""
    v = 0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0],
                        M[:, 1, 0] - M[:, 0, 1]], axis=-1)
    c = 0.5 * (M[:, 0, 0] + M[:, 1, 1] + M[:, 2, 2] - 1.0)
    s = np.linalg.norm(v, axis=-1)
    theta = np.arctan2(s, c)
    out = v * np.where(s > 1e-9, theta / np.maximum(s, 1e-12), 1.0)[:, None]
    far = c < -0.99
    if far.any():
        out[far] = so3_log(M[far])
    return out


class KeypointsTask(mink.Task):
    """Frame tasks on several bodies at once (one `mj_jacBody` per body, errors vectorised).

    Error per body: [p - p_target (world, m), log(R R_target^T) (world rotation vector, rad)];
    Jacobian: MuJoCo's world-aligned body Jacobian (exact for positions, first order for
    orientations). Costs per body: position cost on the first three rows, orientation cost on the
    last three.
    """

    def __init__(self, model: mujoco.MjModel, body_ids: np.ndarray, position_costs: np.ndarray,
                 orientation_costs: np.ndarray, gain: float = 1.0, lm_damping: float = 0.0):
        self.body_ids = np.asarray(body_ids, dtype=np.int64)
        self.K = int(self.body_ids.size)
        super().__init__(cost=np.zeros(6 * self.K), gain=gain, lm_damping=lm_damping)
        self.model = model
        self.set_costs(position_costs, orientation_costs)
        self.p_target = np.zeros((self.K, 3))
        self.R_target = np.tile(np.eye(3), (self.K, 1, 1))
        self._jac = np.zeros((6 * self.K, model.nv))

    def set_costs(self, position_costs: np.ndarray, orientation_costs: np.ndarray) -> None:
        c = self.cost.reshape(self.K, 2, 3)
        c[:, 0, :] = np.asarray(position_costs, dtype=np.float64)[:, None]
        c[:, 1, :] = np.asarray(orientation_costs, dtype=np.float64)[:, None]

    def set_targets(self, p_target: np.ndarray, R_target: np.ndarray) -> None:
        """(K, 3) positions and (K, 3, 3) rotations in the world."""
        self.p_target = np.asarray(p_target, dtype=np.float64)
        self.R_target = np.asarray(R_target, dtype=np.float64)

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        data = configuration.data
        e = np.empty((self.K, 2, 3))
        e[:, 0] = data.xpos[self.body_ids] - self.p_target
        R = data.xmat[self.body_ids].reshape(-1, 3, 3)
        e[:, 1] = _rotvec_of_matrices(R @ np.swapaxes(self.R_target, -1, -2))
        return e.reshape(-1)

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        data = configuration.data
        jac = self._jac
        for k, b in enumerate(self.body_ids):
            mujoco.mj_jacBody(self.model, data, jac[6 * k:6 * k + 3], jac[6 * k + 3:6 * k + 6],
                              int(b))
        return jac


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (K, 3) arrays (np.cross is slow for small arrays)."""
    return np.stack([a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]], axis=1)


class CollisionLimit(mink.CollisionAvoidanceLimit):
    """mink's `CollisionAvoidanceLimit` (its geom pairs and broadphase) with two changes.

    For each geom pair closer than `collision_detection_distance` (distance d, witness points
    p1, p2, normal n from p1 to p2): n . (v(p2) - v(p1)) dq >= -gain (d - d_min), i.e. a pair may
    close by at most `gain` of its margin in one step, and a pair already closer than d_min (or
    penetrating) must open by `gain` of its deficit (mink only stops it from closing further).
    The normal Jacobians come from one `mj_jacBody` per involved body and the witness points'
    offsets, vectorised over the pairs (mink calls `mj_jac` twice per pair). Bounds are
    displacements of one step; only the active rows are returned.
    """

    def __init__(self, model: mujoco.MjModel, geom_pairs, **kwargs: Any):
        super().__init__(model, geom_pairs, **kwargs)
        ids = np.array(self.geom_id_pairs, dtype=np.int64).reshape(-1, 2)
        self._g = ids
        self._b = model.geom_bodyid[ids] if ids.size else ids
        self._g_list = [(int(a), int(b)) for a, b in ids]
        self._ft_buf = np.zeros((max(len(self._g_list), 1), 6))
        self._jp = np.zeros((model.nbody, 3, model.nv))
        self._jr = np.zeros((model.nbody, 3, model.nv))

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float
                                ) -> mink.Constraint:
        del dt
        model, data = self.model, configuration.data
        if self.max_num_contacts == 0:
            return mink.Constraint()
        if self.broadphase and self.max_num_contacts >= self.broadphase_min_pairs:
            indices = self._broadphase_survivors(data)
        else:
            indices = np.arange(self.max_num_contacts)
        distmax = self.collision_detection_distance
        idx_list = indices.tolist() if isinstance(indices, np.ndarray) else list(indices)
        F = self._ft_buf[:len(idx_list)]
        pairs = self._g_list
        act, dists = [], []
        k = 0
        for idx in idx_list:
            g1, g2 = pairs[idx]
            dist = mujoco.mj_geomDistance(model, data, g1, g2, distmax, F[k])
            if abs(dist - distmax) < 1e-12:
                continue
            act.append(idx)
            dists.append(dist)
            k += 1
        if not act:
            return mink.Constraint()
        act_i = np.array(act)
        d = np.array(dists)
        p1, p2 = F[:k, :3], F[:k, 3:]
        n = p2 - p1
        nn = np.sqrt(np.einsum("ki,ki->k", n, n))
        small = nn < 1e-9
        if small.any():  # touching: the normal from geom centre to geom centre
            g = self._g[act_i[small]]
            n[small] = data.geom_xpos[g[:, 1]] - data.geom_xpos[g[:, 0]]
            nn[small] = np.linalg.norm(n[small], axis=1)
        n = n / np.maximum(nn, 1e-12)[:, None]
        b = self._b[act_i]
        for body in np.unique(b):
            mujoco.mj_jacBody(model, data, self._jp[body], self._jr[body], int(body))
        r1 = p1 - data.xpos[b[:, 0]]
        r2 = p2 - data.xpos[b[:, 1]]
        # n . v(p) with v(p) = v_o + w x r:  n . Jp + (r x n) . Jr
        row = (np.einsum("ki,kij->kj", n, self._jp[b[:, 1]] - self._jp[b[:, 0]])
               + np.einsum("ki,kij->kj", _cross(r2, n), self._jr[b[:, 1]])
               - np.einsum("ki,kij->kj", _cross(r1, n), self._jr[b[:, 0]]))
        sign = np.where(d >= 0, -1.0, 1.0)[:, None]
        h = self.gain * (d - self.minimum_distance_from_collisions) + self.bound_relaxation
        return mink.Constraint(G=sign * row, h=h)


def body_spheres(model: mujoco.MjModel, body: int) -> list[tuple[np.ndarray, float]]:
    """Spheres (centre in the body frame, radius) covering the lowest points of a body's
    collision geoms: both end spheres of each capsule, each sphere, the 8 corners of each box
    (radius 0). Other geom types are skipped."""
    out: list[tuple[np.ndarray, float]] = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or not (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue
        pos = model.geom_pos[g].copy()
        R = quat_to_matrix(model.geom_quat[g])
        size = model.geom_size[g]
        kind = model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            for sgn in (-1.0, 1.0):
                out.append((pos + sgn * size[1] * R[:, 2], float(size[0])))
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            out.append((pos, float(size[0])))
        elif kind == mujoco.mjtGeom.mjGEOM_BOX:
            for corner in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3):
                out.append((pos + R @ (corner * size[:3]), 0.0))
    return out


class FloorLimit(mink.Limit):
    """Spheres fixed on robot bodies stay on or above the floor z = 0: z + J_z dq >= r for a
    sphere of radius r centred at height z (one that is lower must rise by its depth); spheres
    higher than `active_height` are left out of the QP."""

    def __init__(self, model: mujoco.MjModel, spheres: list[tuple[int, np.ndarray, float]],
                 gain: float = 0.95, active_height: float = 0.15):
        self.model = model
        bodies = sorted({int(b) for b, _, _ in spheres})
        self.bodies = np.array(bodies, dtype=np.int64)
        self.point_body = np.array([bodies.index(int(b)) for b, _, _ in spheres], dtype=np.int64)
        self.local = np.array([p for _, p, _ in spheres], dtype=np.float64).reshape(-1, 3)
        self.radius = np.array([r for _, _, r in spheres], dtype=np.float64)
        self.gain = gain
        self.active_height = active_height
        self._jacp = np.zeros((len(bodies), 3, model.nv))
        self._jacr = np.zeros((len(bodies), 3, model.nv))

    def world_points(self, data: mujoco.MjData) -> np.ndarray:
        """(N, 3) world positions of the sphere centres."""
        b = self.bodies[self.point_body]
        R = data.xmat[b].reshape(-1, 3, 3)
        return data.xpos[b] + np.einsum("nij,nj->ni", R, self.local)

    def clearance(self, data: mujoco.MjData) -> np.ndarray:
        """(N,) height of each sphere's bottom above the floor (m; negative = below)."""
        return self.world_points(data)[:, 2] - self.radius

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float
                                ) -> mink.Constraint:
        del dt
        data = configuration.data
        pts = self.world_points(data)
        z = pts[:, 2] - self.radius
        near = z < self.active_height
        if not near.any():
            return mink.Constraint()
        idx = np.where(near)[0]
        for i in np.unique(self.point_body[idx]):
            mujoco.mj_jacBody(self.model, data, self._jacp[i], self._jacr[i], int(self.bodies[i]))
        pb = self.point_body[idx]
        r = pts[idx] - data.xpos[self.bodies[pb]]
        # z velocity of a point p = o + r on the body: v_o,z + (w x r)_z = v_o,z + w_x r_y - w_y r_x
        Jz = (self._jacp[pb, 2] + r[:, 1:2] * self._jacr[pb, 0] - r[:, 0:1] * self._jacr[pb, 1])
        zi = z[idx]
        h = np.where(zi > 0.0, self.gain * zi, zi)
        return mink.Constraint(G=-Jz, h=h)


class TendonLimit(mink.Limit):
    """The model's limited fixed tendons (linear couplings of joints, e.g. the G1's ankle
    pitch/roll linkage): lo <= sum_i coef_i q_i <= hi."""

    def __init__(self, model: mujoco.MjModel, gain: float = 0.95):
        rows, qcoef, lo, hi = [], [], [], []
        for t in range(model.ntendon):
            if not model.tendon_limited[t]:
                continue
            adr, num = int(model.tendon_adr[t]), int(model.tendon_num[t])
            if any(model.wrap_type[adr + k] != mujoco.mjtWrap.mjWRAP_JOINT for k in range(num)):
                continue
            row = np.zeros(model.nv)
            qc = np.zeros(model.nq)
            for k in range(num):
                j = int(model.wrap_objid[adr + k])
                row[model.jnt_dofadr[j]] += model.wrap_prm[adr + k]
                qc[model.jnt_qposadr[j]] += model.wrap_prm[adr + k]
            rows.append(row)
            qcoef.append(qc)
            lo.append(model.tendon_range[t, 0])
            hi.append(model.tendon_range[t, 1])
        self.A = np.array(rows).reshape(-1, model.nv)
        self.Aq = np.array(qcoef).reshape(-1, model.nq)
        self.lo = np.array(lo)
        self.hi = np.array(hi)
        self.gain = gain
        self.G = np.vstack([self.A, -self.A])

    @property
    def count(self) -> int:
        return int(self.A.shape[0])

    def lengths(self, qpos: np.ndarray) -> np.ndarray:
        """(..., n) tendon lengths of (..., nq) configurations."""
        return np.asarray(qpos) @ self.Aq.T

    def compute_qp_inequalities(self, configuration: mink.Configuration, dt: float
                                ) -> mink.Constraint:
        del dt
        if self.count == 0:
            return mink.Constraint()
        L = self.Aq @ configuration.data.qpos
        up, down = self.hi - L, L - self.lo
        h = np.concatenate([np.where(up > 0, self.gain * up, up),
                            np.where(down > 0, self.gain * down, down)])
        return mink.Constraint(G=self.G, h=h)


# ---------------------------------------------------------------------------------------------
# robot geometry


def robot_qpos(rm: RobotModel, joints: dict[str, float], *,
               base_pos: np.ndarray | None = None,
               base_quat_wxyz: np.ndarray | None = None) -> np.ndarray:
    """A qpos with the named joint angles (others 0) and the base pose (default: identity)."""
    m = rm.model
    q = np.zeros(m.nq)
    q[3] = 1.0
    if base_pos is not None:
        q[0:3] = base_pos
    if base_quat_wxyz is not None:
        q[3:7] = base_quat_wxyz
    for name, v in joints.items():
        q[m.jnt_qposadr[m.joint(name).id]] = v
    return q


def _body_ids(rm: RobotModel, names: list[str] | tuple[str, ...]) -> np.ndarray:
    return np.array([rm.model.body(n).id for n in names], dtype=np.int64)


def robot_geometry(rm: RobotModel) -> RobotGeometry:
    """The robot's anchor geometry in its T-pose (`targets.RobotGeometry`)."""
    spec, m = rm.spec, rm.model
    d = mujoco.MjData(m)
    d.qpos[:] = robot_qpos(rm, spec.tpose)
    mujoco.mj_kinematics(m, d)
    names = spec.anchor_names
    ids = _body_ids(rm, [a.body for a in spec.anchors])
    p = d.xpos[ids].copy()
    R = d.xmat[ids].reshape(-1, 3, 3).copy()
    index = {n: i for i, n in enumerate(names)}
    parents = tuple(-1 if a.parent is None else index[a.parent] for a in spec.anchors)
    A = len(names)
    offsets = np.zeros((A, 3))
    lengths = np.zeros(A)
    for a in range(A):
        if parents[a] >= 0:
            rel = p[a] - p[parents[a]]
            offsets[a] = R[parents[a]].T @ rel
            lengths[a] = float(np.linalg.norm(rel))
    feet = tuple(index[f.anchor] for f in spec.feet)
    root = parents.index(-1)
    sole_z = []
    for a in feet:
        spheres = body_spheres(m, int(ids[a]))
        if not spheres:
            raise ValueError(f"foot body {spec.anchors[a].body!r} has no collision geoms")
        sole_z.append(min((R[a] @ c)[2] - r for c, r in spheres))
    ankle_height = float(-np.mean(sole_z))
    above = float(np.mean([p[root, 2] - p[a, 2] for a in feet]))
    return RobotGeometry(anchor_names=names, parents=parents,
                         kinds=tuple(a.kind for a in spec.anchors),
                         joints=tuple(a.joint for a in spec.anchors), offsets=offsets,
                         lengths=lengths, R_B_link=R_WORLD_HUMAN_REST.T @ R,
                         pelvis_above_ankle=above, ankle_height=ankle_height, feet=feet)


def collision_geom_groups(rm: RobotModel) -> list[tuple[str, list[int], list[int]]]:
    """(name, geoms a, geoms b) of each `RobotSpec.collision_pairs` entry (collision geoms only,
    `geoms_per_body` largest per body when set)."""
    m = rm.model

    def geoms(bodies: tuple[str, ...], per_body: int) -> list[int]:
        out: list[int] = []
        for b in bodies:
            bid = m.body(b).id
            gs = [g for g in range(m.ngeom) if m.geom_bodyid[g] == bid
                  and (m.geom_contype[g] or m.geom_conaffinity[g])]
            if per_body > 0:
                gs = sorted(gs, key=lambda g: -float(m.geom_rbound[g]))[:per_body]
            out += gs
        return out

    return [(p.name, geoms(p.bodies_a, p.geoms_per_body), geoms(p.bodies_b, p.geoms_per_body))
            for p in rm.spec.collision_pairs]


def _collision_limit(rm: RobotModel, config: RetargetConfig) -> CollisionLimit | None:
    pairs = [(a, b) for _, a, b in collision_geom_groups(rm) if a and b]
    if not pairs:
        return None
    return CollisionLimit(
        rm.model, pairs, gain=0.85,
        minimum_distance_from_collisions=config.collision_min_distance_m,
        collision_detection_distance=config.collision_detection_distance_m)


# ---------------------------------------------------------------------------------------------
# the solver


class RetargetSolver:
    """Per-frame IK for one robot model (module docstring). Not thread-safe."""

    def __init__(self, rm: RobotModel, config: RetargetConfig | None = None, fps: float = 30.0):
        self.rm = rm
        self.config = config or RetargetConfig()
        self.fps = float(fps)
        spec, m = rm.spec, rm.model
        self.geometry = robot_geometry(rm)
        self.cfg = mink.Configuration(m)
        index = {n: i for i, n in enumerate(spec.anchor_names)}
        self.task_anchor = np.array([index[t.anchor] for t in spec.tasks], dtype=np.int64)
        self.base_pos_cost = np.array([t.position_cost for t in spec.tasks])
        self.base_ori_cost = np.array([t.orientation_cost for t in spec.tasks])
        self.keypoints = KeypointsTask(
            m, _body_ids(rm, [spec.anchor(t.anchor).body for t in spec.tasks]),
            self.base_pos_cost, self.base_ori_cost)
        # the task row of each foot (-1: the foot's anchor is not tracked)
        self.foot_task = [next((i for i, t in enumerate(spec.tasks) if t.anchor == f.anchor), -1)
                          for f in spec.feet]
        self.q_posture = robot_qpos(rm, spec.posture)
        posture_cost = np.full(m.nv, spec.posture_cost)
        for name, c in (spec.posture_joint_costs or {}).items():
            posture_cost[m.jnt_dofadr[m.joint(name).id]] = c
        self.posture = mink.PostureTask(m, cost=posture_cost)
        self.posture.set_target(self.q_posture)
        self.smooth = mink.PostureTask(m, cost=spec.smoothness_cost)
        self.tasks: list[mink.Task] = [self.keypoints, self.posture, self.smooth]

        # box bounds: hinge/slide joint ranges and speeds (free-joint dofs unbounded)
        limited = (m.jnt_limited.astype(bool) & (m.jnt_type != mujoco.mjtJoint.mjJNT_FREE)
                   & (m.jnt_type != mujoco.mjtJoint.mjJNT_BALL))
        self.box_dof = m.jnt_dofadr[limited].astype(np.int64)
        self.box_qadr = m.jnt_qposadr[limited].astype(np.int64)
        self.box_range = m.jnt_range[limited].copy()
        self.vel_step = np.full(self.box_dof.size, np.inf)
        if self.config.velocity_limits:
            jnames = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
                      for j in np.where(limited)[0]]
            self.vel_step = np.array([spec.max_velocity.get(n, np.inf) for n in jnames]) / self.fps
        self.q_prev: np.ndarray | None = None

        self.limits: list[mink.Limit] = []
        self.tendons = TendonLimit(m)
        if self.config.tendon_limits and self.tendons.count:
            self.limits.append(self.tendons)
        # every robot body's collision geometry stays above the floor (feet, hands, knees, ...)
        self.floor = FloorLimit(m, [(b, c, r) for b in range(1, m.nbody)
                                    for c, r in body_spheres(m, b)])
        if self.config.floor_limit:
            self.limits.append(self.floor)
        self.collision = (_collision_limit(rm, self.config) if self.config.collision_avoidance
                          else None)
        self.anchor_ids = _body_ids(rm, [a.body for a in spec.anchors])
        self.qp_failures = 0
        self.nv = m.nv

    # -- one step

    def _objective(self) -> tuple[np.ndarray, np.ndarray]:
        Ws, es, mu = [], [], 0.0
        for task in self.tasks:
            W, e, m = task.compute_qp_residual(self.cfg)
            Ws.append(W)
            es.append(e)
            mu += m
        W = np.vstack(Ws)
        H = W.T @ W
        H.flat[:: self.nv + 1] += self.config.damping + mu
        c = -(np.concatenate(es) @ W)
        return H, c

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        q = self.cfg.data.qpos[self.box_qadr]
        g = self.config.joint_limit_gain
        lo = np.full(self.nv, -_BIG)
        hi = np.full(self.nv, _BIG)
        blo = np.minimum(g * (self.box_range[:, 0] - q), 0.0)
        bhi = np.maximum(g * (self.box_range[:, 1] - q), 0.0)
        if self.q_prev is not None:
            qp = self.q_prev[self.box_qadr]
            blo = np.maximum(blo, np.minimum(qp - self.vel_step - q, 0.0))
            bhi = np.minimum(bhi, np.maximum(qp + self.vel_step - q, 0.0))
        else:
            blo = np.maximum(blo, -self.config.init_step_rad)
            bhi = np.minimum(bhi, self.config.init_step_rad)
        lo[self.box_dof] = blo
        hi[self.box_dof] = bhi
        return lo, hi

    def _inequalities(self, with_collision: bool) -> tuple[np.ndarray, np.ndarray]:
        Gs, hs = [], []
        limits = list(self.limits)
        if with_collision and self.collision is not None:
            limits.append(self.collision)
        for lim in limits:
            con = lim.compute_qp_inequalities(self.cfg, 1.0)
            if con.inactive:
                continue
            keep = np.isfinite(con.h)
            if keep.any():
                Gs.append(con.G[keep])
                hs.append(con.h[keep])
        if not Gs:
            return np.zeros((0, self.nv)), np.zeros(0)
        return np.vstack(Gs), np.concatenate(hs)

    def _solve_qp(self, H, c, lo, hi, G, h) -> np.ndarray | None:
        if self.config.solver == "daqp":
            import daqp

            bu = np.concatenate([hi, h])
            bl = np.concatenate([lo, np.full(h.shape, -_BIG)])
            sense = np.zeros(bu.shape, dtype=np.int32)
            x, _, flag, _ = daqp.solve(H, c, G, bu, bl, sense)
            return np.asarray(x) if flag > 0 else None
        import qpsolvers

        free = lo <= -_BIG
        lb = np.where(free, -np.inf, lo)
        ub = np.where(free, np.inf, hi)
        return qpsolvers.solve_qp(H, c, G if len(h) else None, h if len(h) else None, lb=lb,
                                  ub=ub, solver=self.config.solver)

    def step(self) -> bool:
        """One IK step from the current configuration; False when no QP had a solution."""
        H, c = self._objective()
        lo, hi = self._bounds()
        for with_collision in (True, False):
            G, h = self._inequalities(with_collision)
            dq = self._solve_qp(H, c, lo, hi, G, h)
            if dq is not None:
                self.cfg.integrate_inplace(dq, 1.0)
                return True
            self.qp_failures += 1
            if self.collision is None:
                break
        return False

    # -- a take

    def solve(self, targets: RobotTargets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(qpos (T, nq), achieved anchor positions (T, A, 3), rotations (T, A, 3, 3))."""
        spec = self.rm.spec
        P, R, planted = targets.positions, targets.rotations, targets.planted
        T = P.shape[0]
        qs = np.zeros((T, self.rm.model.nq))
        ap = np.zeros((T, len(self.anchor_ids), 3))
        aR = np.zeros((T, len(self.anchor_ids), 3, 3))
        if T == 0:
            return qs, ap, aR
        root = self.geometry.parents.index(-1)
        q0 = self.q_posture.copy()
        q0[0:3] = P[0, root]
        q0[3:7] = matrix_to_quat(R[0, root])
        self.cfg.update(q0)
        self.q_prev = None
        Pt, Rt = P[:, self.task_anchor], R[:, self.task_anchor]
        pos_cost = np.broadcast_to(self.base_pos_cost, (T, len(spec.tasks))).copy()
        ori_cost = np.broadcast_to(self.base_ori_cost, (T, len(spec.tasks))).copy()
        for f, k in enumerate(self.foot_task):
            if k >= 0:
                pos_cost[planted[:, f], k] = spec.contact_cost[0]
                ori_cost[planted[:, f], k] = spec.contact_cost[1]
        data = self.cfg.data
        for t in range(T):
            self.keypoints.set_targets(Pt[t], Rt[t])
            self.keypoints.set_costs(pos_cost[t], ori_cost[t])
            self.smooth.set_target(data.qpos)
            n = self.config.init_iterations if t == 0 else self.config.iterations
            for _ in range(n):
                self.step()
            self.q_prev = data.qpos.copy()
            qs[t] = data.qpos
            ap[t] = data.xpos[self.anchor_ids]
            aR[t] = data.xmat[self.anchor_ids].reshape(-1, 3, 3)
        return qs, ap, aR


def _as_model(robot: str | RobotSpec | RobotModel) -> RobotModel:
    if isinstance(robot, RobotModel):
        return robot
    spec = get_robot(robot) if isinstance(robot, str) else robot
    return load_robot_model(spec)


def retarget_motion(joints_world: np.ndarray, R_world_B: np.ndarray, contacts: np.ndarray | None,
                    fps: float, robot: str | RobotSpec | RobotModel = "unitree_g1", *,
                    config: RetargetConfig | None = None,
                    t_ns: np.ndarray | None = None) -> RetargetResult:
    """Retarget a human take to a robot.

    joints_world (T, 22, 3) m and R_world_B (T, 22, 3, 3) (or (T, 22, 4) wxyz) bone rotations on
    the SMPL topology in a Z-up world; contacts (T, 21) probabilities of joints 1..21 (None:
    estimated from the foot motion); fps (Hz); robot: a name, `RobotSpec` (model found by
    `model.load_robot_model`) or a loaded `RobotModel`. Frames must be finite.
    """
    cfg = config or RetargetConfig()
    J = np.asarray(joints_world, dtype=np.float64)
    Rb = np.asarray(R_world_B, dtype=np.float64)
    if Rb.shape[-1] == 4 and Rb.ndim == 3:
        Rb = quat_to_matrix(Rb)
    T = J.shape[0] if J.ndim == 3 else 0
    if T == 0:
        raise ValueError("the take has no frames")
    if J.shape != (T, 22, 3) or Rb.shape != (T, 22, 3, 3):
        raise ValueError(f"joints_world must be (T, 22, 3) and R_world_B (T, 22, 3, 3); got "
                         f"{J.shape}, {Rb.shape}")
    if not (np.isfinite(J).all() and np.isfinite(Rb).all()):
        raise ValueError("joints_world / R_world_B have non-finite values (fill invalid frames)")
    if contacts is not None and np.shape(contacts) != (T, 21):
        raise ValueError(f"contacts must be (T, 21), got {np.shape(contacts)}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps}")
    rm = _as_model(robot)
    solver = RetargetSolver(rm, cfg, fps)
    targets = build_targets(rm.spec, solver.geometry, J, Rb, contacts, fps,
                            contact_threshold=cfg.contact_threshold,
                            min_contact_frames=cfg.min_contact_frames,
                            max_gap_frames=cfg.max_gap_frames,
                            blend_frames=int(round(cfg.blend_s * fps)))
    t0 = time.perf_counter()
    qpos, ap, aR = solver.solve(targets)
    solve_s = time.perf_counter() - t0
    if t_ns is None:
        t_ns = np.round(np.arange(T) * 1e9 / fps).astype(np.int64)
    return RetargetResult(robot=rm.spec.name, qpos=qpos, joint_names=rm.joint_names,
                          fps=float(fps), t_ns=np.asarray(t_ns, dtype=np.int64), targets=targets,
                          anchor_positions=ap, anchor_rotations=aR, model=rm, config=cfg,
                          solve_s=solve_s, qp_failures=solver.qp_failures,
                          provenance={"robot": rm.spec.name, "model_path": rm.path,
                                      "model_source": rm.source, "model_sha256": rm.sha256,
                                      "scale": targets.scale, "config": cfg.to_dict()})

