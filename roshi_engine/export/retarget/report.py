"""Robot-readiness report of a retargeted take: can a robot (or a motion tracker trained on it)
use this motion as it is?

Everything is measured on the output configurations (`qpos`, through MuJoCo forward kinematics
and collision detection), so an edited motion can be checked too:
- joint limits: frames where a joint is past its MJCF range (or a limited fixed tendon, e.g. the
  G1's ankle linkage, past its range) by more than `joint_limit_tol_deg`;
- joint speed: frames where |dq/dt| exceeds the robot's speed limit (`RobotSpec.max_velocity`);
- foot skating: while a foot is planted (`targets.planted`), the horizontal distance (cm) of its
  ankle body from where the contact began;
- penetration: depth (cm) of robot geoms below the floor (MuJoCo contacts with the floor);
- self-collisions: MuJoCo contacts between two robot bodies deeper than
  `self_collision_depth_cm` (pairs that already touch in the robot's nominal poses are ignored);
- tracking residuals: distance (cm) and angle (deg) between each tracked body and its target.
The take is cut into segments: the session's markers (`roshi marker`) when it has any (a segment
runs from one marker to the next, labelled by the marker; the part before the first marker is
"start"), else fixed chunks of `segment_s`. A segment passes when none of the thresholds
(`ReadinessThresholds`) is exceeded; the take passes when every segment does.

JSON (`report.json`, `READINESS_FORMAT`): robot, model, num_frames, fps, duration_s, pass,
thresholds, summary (metrics of the whole take), segments (label, start/end frame, seconds and
UTC ns, pass, failures, metrics). Metrics: joint_limit {frames, max_excess_deg, worst},
velocity {frames, max_ratio, worst}, foot_skate_cm {max, mean, planted_frames},
penetration_cm {max, frames}, self_collision {frames, max_depth_cm, pairs},
tracking {position_cm {mean, p95, max}, orientation_deg {mean, p95, max}, per_anchor}.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from roshi_engine.errors import InputFileError

__all__ = [
    "READINESS_FORMAT",
    "ReadinessThresholds",
    "Segment",
    "FrameMetrics",
    "segments_from_markers",
    "frame_metrics",
    "readiness_report",
    "format_report",
    "report_path",
    "load_readiness_report",
]

READINESS_FORMAT = "roshi.retarget.readiness/1"


@dataclass(frozen=True)
class ReadinessThresholds:
    """Pass/fail limits of a segment."""

    joint_limit_tol_deg: float = 0.1
    velocity_ratio: float = 1.0
    """Largest |dq/dt| / v_max allowed."""
    max_skate_cm: float = 2.0
    max_penetration_cm: float = 1.0
    self_collision_depth_cm: float = 0.5
    """Contacts between robot bodies deeper than this count as self-collisions."""
    max_tracking_cm: float = 20.0
    """Largest allowed position residual of a tracked body."""
    mean_tracking_cm: float = 8.0
    """Largest allowed mean position residual over the tracked bodies."""
    segment_s: float = 10.0
    """Chunk length when the session has no markers."""


@dataclass(frozen=True)
class Segment:
    label: str
    start: int
    """First frame."""
    end: int
    """One past the last frame."""


@dataclass(frozen=True, eq=False)
class FrameMetrics:
    """Per-frame measurements of a take (module docstring), computed once."""

    limit_excess: np.ndarray
    """(T, n + tendons) rad (tendon units for tendons) past the range, 0 inside."""
    limit_names: tuple[str, ...]
    speed_ratio: np.ndarray
    """(T, n) |dq/dt| / v_max (0 in the first frame and for joints without a limit)."""
    skate_m: np.ndarray
    """(T, F) horizontal drift of a planted foot from its touch-down position (0 when free)."""
    planted: np.ndarray
    """(T, F) bool."""
    penetration_m: np.ndarray
    """(T,) deepest robot geom below the floor."""
    self_depth_m: np.ndarray
    """(T,) deepest contact between two robot bodies (0 if none)."""
    self_pairs: list[dict[str, float]]
    """Per frame: body pair "a/b" -> depth (m) of the contacts deeper than the tolerance."""
    track_pos_m: np.ndarray
    """(T, K) position residuals of the tracked anchors (nan where the position is not
    tracked)."""
    track_rot_rad: np.ndarray
    """(T, K) orientation residuals (nan where the orientation is not tracked)."""
    tracked_names: tuple[str, ...]


def segments_from_markers(t_ns: np.ndarray, markers: list[dict[str, Any]], fps: float,
                          segment_s: float = 10.0) -> list[Segment]:
    """Segments of a take with frame times `t_ns` (module docstring). `markers`: events with
    `t_utc_ns` and `label` (from `roshi_engine.session.markers.read_events`)."""
    t = np.asarray(t_ns, dtype=np.int64)
    T = int(t.shape[0])
    if T == 0:
        return []
    cuts = []
    for m in sorted(markers, key=lambda e: int(e["t_utc_ns"])):
        k = int(np.searchsorted(t, int(m["t_utc_ns"]), side="left"))
        if 0 <= k < T:
            cuts.append((k, str(m.get("label", "") or "marker")))
    if cuts:
        bounds = {0: "start"}
        for k, label in cuts:
            bounds[k] = label
        ks = sorted(bounds)
        return [Segment(bounds[k], k, nxt) for k, nxt in zip(ks, ks[1:] + [T])]
    n = max(1, int(round(segment_s * fps)))
    return [Segment(f"chunk {i + 1}", s, min(s + n, T)) for i, s in enumerate(range(0, T, n))]


def _structural_pairs(model: mujoco.MjModel, floor: int, qposes: list[np.ndarray]) -> set:
    d = mujoco.MjData(model)
    out = set()
    for q in qposes:
        d.qpos[:] = q
        d.qpos[2] += 5.0  # away from the floor
        mujoco.mj_kinematics(model, d)
        mujoco.mj_collision(model, d)
        for c in d.contact[:d.ncon]:
            if floor not in (c.geom1, c.geom2):
                out.add((min(c.geom1, c.geom2), max(c.geom1, c.geom2)))
    return out


def frame_metrics(result: Any, thresholds: ReadinessThresholds | None = None,
                  qpos: np.ndarray | None = None) -> FrameMetrics:
    """Measure a `RetargetResult` (or its `qpos` replaced by `qpos`)."""
    from roshi_engine.export.retarget.ik import TendonLimit, robot_qpos

    th = thresholds or ReadinessThresholds()
    rm = result.model
    spec, m = rm.spec, rm.model
    q = np.asarray(result.qpos if qpos is None else qpos, dtype=np.float64)
    T = q.shape[0]
    fps = float(result.fps)
    joints = list(range(1, m.njnt))
    qadr = m.jnt_qposadr[joints]
    rng = m.jnt_range[joints]
    lim = m.jnt_limited[joints].astype(bool)
    qj = q[:, qadr]
    excess = np.where(lim, np.maximum(np.maximum(rng[:, 0] - qj, qj - rng[:, 1]), 0.0), 0.0)
    names = list(rm.joint_names)
    tendons = TendonLimit(m)
    if tendons.count:
        L = tendons.lengths(q)
        excess = np.concatenate([excess, np.maximum(np.maximum(tendons.lo - L, L - tendons.hi),
                                                    0.0)], axis=1)
        names += [f"tendon {i}" for i in range(tendons.count)]
    vmax = np.array([spec.max_velocity.get(n, np.inf) for n in rm.joint_names])
    speed = np.zeros((T, len(rm.joint_names)))
    if T > 1:
        speed[1:] = np.abs(np.diff(qj, axis=0)) * fps / vmax

    index = {n: i for i, n in enumerate(spec.anchor_names)}
    body_ids = np.array([m.body(a.body).id for a in spec.anchors])
    feet = [index[f.anchor] for f in spec.feet]
    tracked = [t for t in spec.tasks if t.position_cost > 0 or t.orientation_cost > 0]
    tk = [index[t.anchor] for t in tracked]
    P = result.targets.positions
    R = result.targets.rotations
    planted = np.asarray(result.targets.planted, dtype=bool)

    ignore = _structural_pairs(m, rm.floor_geom, [robot_qpos(rm, spec.tpose),
                                                  robot_qpos(rm, spec.posture),
                                                  robot_qpos(rm, {})])
    d = mujoco.MjData(m)
    pen = np.zeros(T)
    self_depth = np.zeros(T)
    pairs: list[dict[str, float]] = []
    pos = np.zeros((T, len(body_ids), 3))
    rot = np.zeros((T, len(body_ids), 3, 3))
    tol = th.self_collision_depth_cm / 100.0
    for t in range(T):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        pos[t] = d.xpos[body_ids]
        rot[t] = d.xmat[body_ids].reshape(-1, 3, 3)
        fr: dict[str, float] = {}
        for c in d.contact[:d.ncon]:
            depth = -float(c.dist)
            if rm.floor_geom in (c.geom1, c.geom2):
                pen[t] = max(pen[t], depth)
                continue
            if (min(c.geom1, c.geom2), max(c.geom1, c.geom2)) in ignore:
                continue
            self_depth[t] = max(self_depth[t], depth)
            if depth > tol:
                b1 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[c.geom1])
                b2 = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, m.geom_bodyid[c.geom2])
                key = "/".join(sorted((b1, b2)))
                fr[key] = max(fr.get(key, 0.0), depth)
        pairs.append(fr)

    skate = np.zeros((T, len(feet)))
    for f, a in enumerate(feet):
        mask = planted[:, f]
        edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
        for s, e in zip(np.where(edges == 1)[0], np.where(edges == -1)[0]):
            skate[s:e, f] = np.linalg.norm(pos[s:e, a, :2] - pos[s, a, :2], axis=-1)

    tp = np.linalg.norm(pos[:, tk] - P[:, tk], axis=-1)
    rel = np.einsum("tkji,tkjl->tkil", rot[:, tk], R[:, tk])
    cosang = np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    tr = np.arccos(cosang)
    no_ori = np.array([t.orientation_cost <= 0 for t in tracked])
    tr[:, no_ori] = np.nan
    tp[:, np.array([t.position_cost <= 0 for t in tracked])] = np.nan
    return FrameMetrics(limit_excess=excess, limit_names=tuple(names), speed_ratio=speed,
                        skate_m=skate, planted=planted, penetration_m=pen,
                        self_depth_m=self_depth, self_pairs=pairs, track_pos_m=tp,
                        track_rot_rad=tr, tracked_names=tuple(t.anchor for t in tracked))


def _r(x: float, nd: int = 3) -> float:
    return float(round(float(x), nd))


def _stats(x: np.ndarray, scale: float) -> dict[str, float]:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"mean": 0.0, "p95": 0.0, "max": 0.0}
    return {"mean": _r(np.mean(x) * scale), "p95": _r(np.percentile(x, 95) * scale),
            "max": _r(np.max(x) * scale)}


def _segment_metrics(fm: FrameMetrics, s: int, e: int, th: ReadinessThresholds
                     ) -> tuple[dict[str, Any], list[str]]:
    sl = slice(s, e)
    ex = fm.limit_excess[sl]
    bad = ex > np.radians(th.joint_limit_tol_deg)
    worst = int(np.argmax(ex.max(axis=0))) if ex.size else 0
    lim = {"frames": int(bad.any(axis=1).sum()),
           "max_excess_deg": _r(np.degrees(ex.max()) if ex.size else 0.0),
           "worst": fm.limit_names[worst] if ex.size and ex.max() > 0 else None}
    sp = fm.speed_ratio[sl]
    vbad = sp > th.velocity_ratio * (1.0 + 1e-4)  # the QP meets its bounds to ~1e-6 rad
    vworst = int(np.argmax(sp.max(axis=0))) if sp.size else 0
    vel = {"frames": int(vbad.any(axis=1).sum()), "max_ratio": _r(sp.max() if sp.size else 0.0),
           "worst": fm.limit_names[vworst] if vbad.any() else None}
    sk = fm.skate_m[sl][fm.planted[sl]]
    skate = {"max": _r(sk.max() * 100 if sk.size else 0.0),
             "mean": _r(sk.mean() * 100 if sk.size else 0.0), "planted_frames": int(sk.size)}
    pe = fm.penetration_m[sl]
    pen = {"max": _r(max(pe.max(), 0.0) * 100 if pe.size else 0.0),
           "frames": int((pe > th.max_penetration_cm / 100.0).sum())}
    sc_pairs: dict[str, float] = {}
    frames = 0
    for fr in fm.self_pairs[s:e]:
        frames += bool(fr)
        for k, v in fr.items():
            sc_pairs[k] = max(sc_pairs.get(k, 0.0), v)
    sc = {"frames": frames, "max_depth_cm": _r(max(sc_pairs.values(), default=0.0) * 100),
          "pairs": sorted(sc_pairs)}
    per = {n: {"mean_cm": _r(np.mean(fm.track_pos_m[sl, k]) * 100),
               "max_cm": _r(np.max(fm.track_pos_m[sl, k]) * 100)}
           for k, n in enumerate(fm.tracked_names)
           if e > s and np.isfinite(fm.track_pos_m[sl, k]).all()}
    track = {"position_cm": _stats(fm.track_pos_m[sl], 100.0),
             "orientation_deg": _stats(fm.track_rot_rad[sl], 180.0 / np.pi), "per_anchor": per}
    metrics = {"joint_limit": lim, "velocity": vel, "foot_skate_cm": skate,
               "penetration_cm": pen, "self_collision": sc, "tracking": track}
    failures = []
    if lim["frames"]:
        failures.append(f"joint limits exceeded in {lim['frames']} frames (max "
                        f"{lim['max_excess_deg']}° at {lim['worst']})")
    if vel["frames"]:
        failures.append(f"speed limits exceeded in {vel['frames']} frames (max "
                        f"{vel['max_ratio']}× at {vel['worst']})")
    if skate["max"] > th.max_skate_cm:
        failures.append(f"foot skating {skate['max']} cm > {th.max_skate_cm} cm")
    if pen["max"] > th.max_penetration_cm:
        failures.append(f"floor penetration {pen['max']} cm > {th.max_penetration_cm} cm")
    if sc["frames"]:
        failures.append(f"self-collisions in {sc['frames']} frames ({', '.join(sc['pairs'])}; "
                        f"max {sc['max_depth_cm']} cm)")
    if track["position_cm"]["max"] > th.max_tracking_cm:
        failures.append(f"tracking residual {track['position_cm']['max']} cm > "
                        f"{th.max_tracking_cm} cm")
    if track["position_cm"]["mean"] > th.mean_tracking_cm:
        failures.append(f"mean tracking residual {track['position_cm']['mean']} cm > "
                        f"{th.mean_tracking_cm} cm")
    return metrics, failures


def readiness_report(result: Any, *, segments: list[Segment] | None = None,
                     thresholds: ReadinessThresholds | None = None,
                     qpos: np.ndarray | None = None) -> dict[str, Any]:
    """The readiness report (module docstring) of a `RetargetResult` as a JSON-safe dict.
    `segments` default to fixed chunks of `thresholds.segment_s`; `qpos` replaces the result's
    configurations (to check an edited motion)."""
    th = thresholds or ReadinessThresholds()
    fm = frame_metrics(result, th, qpos)
    T = fm.penetration_m.shape[0]
    fps = float(result.fps)
    t_ns = np.asarray(result.t_ns, dtype=np.int64)
    if segments is None:
        segments = segments_from_markers(t_ns, [], fps, th.segment_s)
    summary, fails = _segment_metrics(fm, 0, T, th)
    segs = []
    for sg in segments:
        met, f = _segment_metrics(fm, sg.start, sg.end, th)
        segs.append({"label": sg.label, "start_frame": sg.start, "end_frame": sg.end,
                     "start_s": _r(sg.start / fps), "end_s": _r(sg.end / fps),
                     "t_start_ns": int(t_ns[sg.start]) if T else 0,
                     "t_end_ns": int(t_ns[sg.end - 1]) if T and sg.end > 0 else 0,
                     "pass": not f, "failures": f, **met})
    rm = result.model
    return {
        "format": READINESS_FORMAT,
        "robot": result.robot,
        "model": {"path": rm.path, "source": rm.source, "sha256": rm.sha256},
        "num_frames": int(T),
        "fps": fps,
        "duration_s": _r(T / fps if fps else 0.0),
        "pass": all(s["pass"] for s in segs) and not fails,
        "failures": fails,
        "thresholds": asdict(th),
        "summary": summary,
        "segments": segs,
    }


def format_report(report: dict[str, Any]) -> list[str]:
    """Human lines of a readiness report."""
    segs = report.get("segments", [])
    ok = sum(1 for s in segs if s["pass"])
    s = report["summary"]
    lines = [f"robot readiness ({report['robot']}): {'PASS' if report['pass'] else 'FAIL'} "
             f"({ok}/{len(segs)} segments pass; {report['num_frames']} frames, "
             f"{report['duration_s']} s)",
             f"  joint limits: {s['joint_limit']['frames']} frames over; speed: "
             f"{s['velocity']['frames']} frames over (max {s['velocity']['max_ratio']}× limit)",
             f"  feet: skate max {s['foot_skate_cm']['max']} cm over "
             f"{s['foot_skate_cm']['planted_frames']} planted foot-frames; penetration max "
             f"{s['penetration_cm']['max']} cm",
             f"  self-collisions: {s['self_collision']['frames']} frames"
             + (f" ({', '.join(s['self_collision']['pairs'])})"
                if s['self_collision']['pairs'] else ""),
             f"  tracking: {s['tracking']['position_cm']['mean']} cm mean, "
             f"{s['tracking']['position_cm']['p95']} cm p95, "
             f"{s['tracking']['position_cm']['max']} cm max; orientation "
             f"{s['tracking']['orientation_deg']['mean']}° mean"]
    for sg in segs:
        tag = "PASS" if sg["pass"] else "FAIL"
        why = "" if sg["pass"] else ": " + "; ".join(sg["failures"])
        lines.append(f"  [{tag}] {sg['start_s']:.1f}-{sg['end_s']:.1f} s {sg['label']}{why}")
    return lines


def report_path(session_dir: str | Path, robot: str) -> Path:
    """<session>/retarget/<robot>/report.json."""
    return Path(session_dir) / "retarget" / robot / "report.json"


def load_readiness_report(session_dir: str | Path, robot: str = "unitree_g1") -> dict[str, Any]:
    """The saved readiness report of a session's retarget to `robot` (`InputFileError` when
    there is none or it is not a readiness report)."""
    path = report_path(session_dir, robot)
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputFileError("does not exist", path=path,
                             hint=f"run `roshi retarget {session_dir} --robot {robot} --out FILE`"
                             ) from None
    except (OSError, ValueError) as e:
        raise InputFileError(f"is not readable JSON ({e})", path=path) from None
    if not isinstance(report, dict) or report.get("format") != READINESS_FORMAT:
        raise InputFileError(f"is not a {READINESS_FORMAT} report", path=path, field="format")
    for key in ("robot", "pass", "summary", "segments"):
        if key not in report:
            raise InputFileError("is missing", path=path, field=key)
    return report
