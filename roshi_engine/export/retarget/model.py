"""Find and load a robot's MuJoCo model (MJCF) for retargeting.

Where a model is looked for, in order (the first that exists wins):
1. `robot_model` (`roshi retarget --robot-model PATH`): an MJCF file, or a folder holding one of the
   robot's `model_files` (`robots.RobotSpec`; e.g. `scenes/scene_g1_29dof.xml`, `scene.xml`,
   `g1_29dof.xml`), or a MuJoCo Menagerie checkout holding the robot's folder;
2. `$MENAGERIE_ROOT/<menagerie_name>/` (a local copy of MuJoCo Menagerie);
3. the `mujoco_menagerie` Python package, when it is installed (it downloads the robot once and
   caches it).
Nothing found raises a one-line `InputFileError` naming every place looked at and how to get a
model offline.

Loading: the MJCF is parsed with `mujoco.MjSpec` (so `<include>`s and mesh folders resolve
relative to the file), a floor plane named "floor" is added when the file has no plane (a bare
robot MJCF whose `<contact>` pairs name the scene's floor then compiles too), and visual-only mesh
geoms (contype = conaffinity = 0) and unused meshes are dropped before compiling: retargeting never
renders, and compiling without the visual meshes takes 30 ms instead of 0.7 s. The robot's own
joints, bodies, collision geoms and limits are unchanged.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from roshi_engine.errors import InputFileError
from roshi_engine.export.retarget.robots import RobotSpec

__all__ = ["RobotModel", "find_robot_model", "load_robot_model", "compile_robot_mjcf"]

MENAGERIE_ENV = "MENAGERIE_ROOT"


@dataclass(frozen=True)
class RobotModel:
    """A compiled robot model and where it came from."""

    spec: RobotSpec
    model: mujoco.MjModel
    """The compiled model (visual meshes dropped; a floor added if the file had none)."""
    path: str
    """The MJCF file that was compiled ("" when the mujoco_menagerie package supplied a spec)."""
    source: str
    """How it was found: "robot_model", "MENAGERIE_ROOT" or "mujoco_menagerie"."""
    sha256: str
    """sha256 of the MJCF text (the top-level file; includes are not hashed)."""
    joint_names: tuple[str, ...]
    """The robot's hinge joints after the floating base, in MJCF (qpos) order."""
    floor_geom: int
    """Geom id of the floor plane."""

    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)


def _candidates_in(folder: Path, robot: RobotSpec) -> list[Path]:
    out = [folder / f for f in robot.model_files]
    out += [folder / robot.menagerie_name / f for f in robot.model_files]
    return out


def _offline_hint(robot: RobotSpec) -> str:
    return (f"offline: copy MuJoCo Menagerie's {robot.menagerie_name} folder (MJCF + meshes) and "
            f"pass --robot-model DIR, or set {MENAGERIE_ENV} to a Menagerie checkout; online: pip "
            "install mujoco-menagerie")


def find_robot_model(robot: RobotSpec, robot_model: str | Path | None = None,
                     *, environ: dict[str, str] | None = None,
                     allow_package: bool = True) -> tuple[Path | None, str]:
    """(MJCF path, source) of the model to load (module docstring for the order).

    Returns `(None, "mujoco_menagerie")` when only the installed package can supply it. Raises
    `InputFileError` naming the places looked at when there is no model.
    """
    env = os.environ if environ is None else environ
    looked: list[str] = []
    if robot_model is not None:
        p = Path(robot_model).expanduser()
        if p.is_file():
            return p, "robot_model"
        if p.is_dir():
            for c in _candidates_in(p, robot):
                if c.is_file():
                    return c, "robot_model"
            raise InputFileError(f"holds none of {', '.join(robot.model_files)} for "
                                 f"{robot.name}", path=p, field="--robot-model",
                                 hint=_offline_hint(robot))
        raise InputFileError("does not exist", path=p, field="--robot-model",
                             hint=_offline_hint(robot))
    looked.append("--robot-model (not given)")
    root = env.get(MENAGERIE_ENV, "")
    if root:
        folder = Path(root).expanduser() / robot.menagerie_name
        for c in [folder / f for f in robot.model_files]:
            if c.is_file():
                return c, MENAGERIE_ENV
        looked.append(f"${MENAGERIE_ENV}/{robot.menagerie_name} = {folder} (no "
                      f"{' / '.join(robot.model_files)})")
    else:
        looked.append(f"${MENAGERIE_ENV} (not set)")
    if allow_package:
        try:
            import mujoco_menagerie  # noqa: F401
        except ImportError:
            looked.append("the mujoco_menagerie package (not installed)")
        else:
            return None, "mujoco_menagerie"
    else:
        looked.append("the mujoco_menagerie package (not tried)")
    raise InputFileError(f"no robot model for {robot.name}; looked at {'; '.join(looked)}",
                         hint=_offline_hint(robot))


def _strip_visuals(spec: mujoco.MjSpec) -> None:
    used = set()
    for g in list(spec.geoms):
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.contype == 0 and g.conaffinity == 0:
            spec.delete(g)
        elif g.type == mujoco.mjtGeom.mjGEOM_MESH:
            used.add(g.meshname)
    for mesh in list(spec.meshes):
        if mesh.name not in used:
            spec.delete(mesh)


def _has_plane(spec: mujoco.MjSpec) -> bool:
    return any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.geoms)


def compile_robot_mjcf(spec_factory, where: str) -> mujoco.MjModel:
    """Compile a robot spec (from `spec_factory()`, called up to twice) with a floor added if it
    has none and visual meshes dropped; if the stripped model does not compile (a body that got
    its mass from visual geoms), the full model is compiled instead."""
    last_error: Exception | None = None
    for strip in (True, False):
        try:
            spec = spec_factory()
            if not _has_plane(spec):
                spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                        size=[0.0, 0.0, 0.01])
            if strip:
                _strip_visuals(spec)
            return spec.compile()
        except Exception as exc:  # mujoco raises ValueError with the XML error text
            last_error = exc
    raise InputFileError(f"does not compile in MuJoCo ({' '.join(str(last_error).split())})",
                         path=where)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _validate(model: mujoco.MjModel, robot: RobotSpec, where: str) -> tuple[tuple[str, ...], int]:
    if model.njnt == 0 or model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
        raise InputFileError("has no floating base (free joint) as its first joint", path=where,
                             hint=f"use the {robot.name} MJCF with its floating base")
    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, robot.root_body)
    if root < 0 or model.jnt_bodyid[0] != root:
        raise InputFileError(f"has no free-floating body {robot.root_body!r}", path=where)
    hinges = [j for j in range(1, model.njnt)]
    if any(model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in hinges):
        raise InputFileError("has non-hinge joints after the floating base", path=where)
    if len(hinges) != robot.num_joints:
        raise InputFileError(f"has {len(hinges)} joints after the floating base; {robot.name} "
                             f"needs {robot.num_joints}", path=where,
                             hint=f"use the {robot.num_joints}-DoF model")
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in hinges)
    missing = [a.body for a in robot.anchors
               if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, a.body) < 0]
    for pair in robot.collision_pairs:
        missing += [b for b in pair.bodies_a + pair.bodies_b
                    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) < 0]
    missing += [n for n in list(robot.tpose) + list(robot.posture) + list(robot.max_velocity)
                + list(robot.posture_joint_costs or {})
                if n not in names]
    if missing:
        raise InputFileError(f"lacks {robot.name} bodies/joints: "
                             f"{', '.join(sorted(set(missing)))}", path=where)
    planes = [g for g in range(model.ngeom) if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE]
    named = [g for g in planes if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) == "floor"]
    floor = (named or planes)[0]
    if abs(float(model.geom_pos[floor][2])) > 1e-9 or not np.allclose(
            model.geom_quat[floor], [1.0, 0.0, 0.0, 0.0]):
        raise InputFileError("has a floor that is not the plane z = 0", path=where)
    return names, int(floor)


def load_robot_model(robot: RobotSpec, robot_model: str | Path | None = None,
                     *, environ: dict[str, str] | None = None) -> RobotModel:
    """Find (`find_robot_model`) and compile the robot's model, checked against the robot table
    (floating base, joint count and names, anchor bodies, a z = 0 floor)."""
    path, source = find_robot_model(robot, robot_model, environ=environ)
    if path is None:
        import mujoco_menagerie as mm

        try:
            entry = mm.get(robot.menagerie_name)
            scene = getattr(entry, "default_scene", None) or "scene"
            model = compile_robot_mjcf(lambda: entry.spec(scene), "mujoco_menagerie")
        except InputFileError:
            raise
        except Exception as exc:
            raise InputFileError(f"could not provide {robot.menagerie_name} "
                                 f"({' '.join(str(exc).split())})", path="mujoco_menagerie",
                                 hint=_offline_hint(robot)) from None
        where, sha = f"mujoco_menagerie:{robot.menagerie_name}", ""
        names, floor = _validate(model, robot, where)
        return RobotModel(robot, model, "", source, sha, names, floor)
    where = str(path)
    model = compile_robot_mjcf(lambda: mujoco.MjSpec.from_file(where), where)
    names, floor = _validate(model, robot, where)
    return RobotModel(robot, model, where, source, _sha256(path), names, floor)
