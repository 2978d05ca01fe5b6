"""The evaluation runner behind `roshi eval`: pose methods scored against ground truth per take.

A dataset is one of:
- a folder of sessions, each holding `gt.npz` (`evaluation.synth`'s layout, or what
  `roshi import optitrack` writes for a real take); a single such session also works;
- a split of the Bandai Namco benchmark, "bandai-namco:dev-mini", "bandai-namco:dev", ...
  (`evaluation.dataset`, clips under `mocap_root`): each clip is synthesised into a session
  first (`evaluation.synth.run_synth`, seed from the clip name, `noise_scale`), cached under
  `work_dir/<split>/<clip>_n<noise>_s<seed>/` so later runs reuse it.

For each take and method (in order):
1. calibrate the session if it has no calibration version yet
   (`calibration.session_calibration.calibrate_session`, vision when the session has tag
   detections, else the pose method); once per take;
2. process it (`pose.process.process_sessions`: skipped when already processed with the same
   inputs and parameters, unless `force`);
3. export the result as npz at the ground truth's frame rate (`export.npz.export_npz`) and read
   it back (`read_export_npz`);
4. score it (`score_prediction`): frames the method marks invalid count as missing, ground-truth
   frames before `calibration_end_ns` are not scored, every other ground-truth frame is matched
   to the nearest prediction within 20 ms (`metrics.match_nearest`, `coverage`), and
   `metrics.evaluate_take` computes every metric, overall and per joint group, over
   `scored_joints`. With `align="yaw"` (the default for real takes, whose ground truth lies in
   the mocap world, `gt metadata["world"] == "mocap"`) the prediction is first moved by the
   rigid yaw + translation that best aligns its pelvis trajectory with the ground truth's.
The pseudo-method "oracle" saves the ground truth itself as the pose result and goes through
steps 3-4: it scores zero and checks the plumbing; "oracle-fk" does the same with the ground
truth's rotations and root but joints by forward kinematics on its skeleton (the floor of a
method with perfect bone rotations). A method that is not installed, or that fails
on a take, is reported with its status and message, never dropped. Tables and plots:
`evaluation.report`.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
import traceback
import warnings
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Literal

import numpy as np

from roshi_engine.body import topology as smpl
from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.evaluation.metrics import (DEFAULT_TOLERANCE_NS, JOINT_GROUPS, MetricsReport,
                                             evaluate_take, match_nearest)

__all__ = [
    "ORACLE",
    "ORACLE_FK",
    "PSEUDO_METHODS",
    "EVAL_METHODS",
    "DEFAULT_METHODS",
    "Status",
    "EvalConfig",
    "TakeEval",
    "DatasetEval",
    "EvalReport",
    "parse_methods",
    "yaw_alignment",
    "align_yaw",
    "score_prediction",
    "save_oracle_result",
    "resolve_dataset",
    "evaluate_take_methods",
    "run_evaluation",
]

ORACLE = "oracle"
"""Pseudo-method: the ground truth exported as a prediction (scores zero)."""
ORACLE_FK = "oracle-fk"
"""Pseudo-method: the ground truth's own rotations and root, joints by forward kinematics on the
ground truth's skeleton (gt metadata): the error floor when the bone rotations are perfect but the
joints come from the body model (zero when the ground truth is itself body-model FK)."""
PSEUDO_METHODS: tuple[str, ...] = (ORACLE, ORACLE_FK)
DEFAULT_METHODS: tuple[str, ...] = ("imu-naive", "imu-root", "roshi-opt", "egoallo", "roshi")
"""The paper's rows (`pose.methods.METHOD_NAMES`)."""
EVAL_METHODS: tuple[str, ...] = (*DEFAULT_METHODS, *PSEUDO_METHODS)
"""Every name `roshi eval --methods` accepts."""

Status = Literal["ok", "unavailable", "failed", "input_error", "no_frames"]
Align = Literal["auto", "none", "yaw"]
ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class EvalConfig:
    """How to run an evaluation (everything but the datasets)."""

    methods: tuple[str, ...] = DEFAULT_METHODS
    """Rows of the table, in order (`EVAL_METHODS`)."""
    out_dir: str | None = None
    """Where tables, CSV, JSON, plots and the exported predictions go (None: nothing written)."""
    work_dir: str | None = None
    """Cache of synthesised sessions (default: `<out_dir>/work`, else a temporary folder)."""
    mocap_root: str | None = None
    """Folder holding the Bandai Namco dataset-1/ and dataset-2/ (split datasets only)."""
    noise_scale: float = 1.0
    """`SynthConfig.noise_scale` of synthesised sessions."""
    seed: int = 0
    """Base seed: synthesis (plus a hash of the clip name) and the methods' `MethodConfig.seed`."""
    max_duration_s: float | None = None
    """Use at most this many seconds of each clip when synthesising (None: all)."""
    calibration_s: float | None = None
    """Length of the synthesised calibration segment (None: synth's default)."""
    device: Literal["cpu", "cuda"] = "cpu"
    """Torch device for the methods."""
    prior_path: str | None = None
    """Motion prior for the diffusion methods (None: the shipped prior)."""
    align: Align = "auto"
    """"none", "yaw" (rigid yaw + translation of the prediction onto the ground truth), or
    "auto": "yaw" for ground truth in the mocap world (real takes), else "none"."""
    force: bool = False
    """Re-run methods even when a result with the same inputs exists."""
    plots: bool = True
    """Write one PNG per take (error over time per joint group)."""
    tol_ns: int = DEFAULT_TOLERANCE_NS
    """Time-matching tolerance (ns)."""


@dataclass(frozen=True)
class TakeEval:
    """One method on one take."""

    dataset: str
    take: str
    session_dir: str
    method: str
    status: Status
    message: str = ""
    metrics: MetricsReport | None = None
    seconds: float = 0.0
    """Wall time of processing + export + scoring (s)."""
    curves: dict[str, np.ndarray] | None = field(default=None, repr=False, compare=False)
    """For plots: "t_s" (T,) seconds from the first scored ground-truth frame and one (T,)
    array per joint group of mean joint error (cm; NaN where unmatched)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: identity, status, message, the flat metrics (`MetricsReport.to_dict`)."""
        d: dict[str, Any] = {"dataset": self.dataset, "take": self.take,
                             "session_dir": self.session_dir, "method": self.method,
                             "status": self.status, "message": self.message,
                             "seconds": round(self.seconds, 3)}
        if self.metrics is not None:
            d["metrics"] = {k: _num(v) for k, v in self.metrics.to_dict().items()}
        return d


def _num(v: Any) -> Any:
    if isinstance(v, (float, np.floating)):
        return None if not np.isfinite(v) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v


_SUM_KEYS: tuple[str, ...] = (
    "mpjpe_cm", "pa_mpjpe_cm", "root_relative_mpjpe_cm", "jae_deg", "bone_direction_error_deg",
    "root_trajectory_error_cm", "aligned_root_trajectory_error_cm", "foot_skating_cm_per_s",
    "gt_foot_skating_cm_per_s", "jitter_m_per_s3", "gt_jitter_m_per_s3", "coverage")


@dataclass(frozen=True)
class DatasetEval:
    """Every method on every take of one dataset (one column of Table III)."""

    label: str
    takes: tuple[TakeEval, ...]
    methods: tuple[str, ...]
    notes: tuple[str, ...] = ()

    def for_method(self, method: str) -> list[TakeEval]:
        return [t for t in self.takes if t.method == method]

    def summary(self, method: str) -> dict[str, Any]:
        """{"status", "takes", "ok_takes", "frames", metric: value}: metrics averaged over the
        scored ground-truth frames of the takes that were scored (each take weighted by its
        scored frames); per-group MPJPE/JAE as "<group>.<metric>". status "ok" (every take
        scored), "partial", or the common status of all takes ("unavailable", "failed", ...)."""
        rows = self.for_method(method)
        ok = [t for t in rows if t.status == "ok" and t.metrics is not None]
        out: dict[str, Any] = {"takes": len(rows), "ok_takes": len(ok)}
        if not rows:
            out["status"] = "not_run"
        elif len(ok) == len(rows):
            out["status"] = "ok"
        elif ok:
            out["status"] = "partial"
        else:
            statuses = {t.status for t in rows}
            out["status"] = statuses.pop() if len(statuses) == 1 else "failed"
            out["message"] = rows[0].message
        w = np.array([t.metrics.num_scored_frames for t in ok], dtype=np.float64)
        out["frames"] = int(w.sum())
        keys = list(_SUM_KEYS) + [f"{g}.{m}" for g in JOINT_GROUPS
                                  for m in ("mpjpe_cm", "jae_deg", "pa_mpjpe_cm")]
        for k in keys:
            vals = np.array([t.metrics.to_dict()[k] for t in ok], dtype=np.float64)
            good = np.isfinite(vals) & (w > 0)
            out[k] = (float(np.sum(vals[good] * w[good]) / np.sum(w[good]))
                      if good.any() else float("nan"))
        return out


@dataclass(frozen=True)
class EvalReport:
    """The whole run: one `DatasetEval` per dataset, and the files written."""

    datasets: tuple[DatasetEval, ...]
    methods: tuple[str, ...]
    config: EvalConfig
    files: dict[str, str] = field(default_factory=dict)

    @property
    def takes(self) -> list[TakeEval]:
        return [t for d in self.datasets for t in d.takes]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: config, per-dataset summaries per method, every take, files."""
        return {
            "format": "roshi-eval", "format_version": 1,
            "config": {k: v for k, v in asdict(self.config).items()},
            "methods": list(self.methods),
            "datasets": [{"label": d.label, "notes": list(d.notes),
                          "summary": {m: {k: _num(v) for k, v in d.summary(m).items()}
                                      for m in self.methods},
                          "takes": [t.to_dict() for t in d.takes]} for d in self.datasets],
            "files": dict(self.files),
        }


# ----------------------------------------------------------------------------------------------
# scoring


def parse_methods(text: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """"imu-naive,roshi" (or a list) -> names, validated against `EVAL_METHODS`; "all" = the
    five paper methods. Raises `RoshiError` (field --methods) for an unknown name."""
    items = text.split(",") if isinstance(text, str) else list(text)
    out: list[str] = []
    for raw in items:
        name = raw.strip()
        if not name:
            continue
        if name == "all":
            out += [m for m in DEFAULT_METHODS if m not in out]
            continue
        if name not in EVAL_METHODS:
            raise RoshiError(f"unknown method {name!r}; use {', '.join(EVAL_METHODS)} or all",
                             field="--methods")
        if name not in out:
            out.append(name)
    if not out:
        raise RoshiError("no method given", field="--methods")
    return tuple(out)


def yaw_alignment(pred_root: np.ndarray, gt_root: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R (3, 3), pred centroid (3,), gt centroid (3,)) of the rotation about world z and the
    translation that best align (N, 3) `pred_root` with `gt_root` (closed form, as
    `metrics.aligned_root_trajectory_error_cm`): p -> R (p - pred centroid) + gt centroid."""
    pm, gm = pred_root.mean(axis=0), gt_root.mean(axis=0)
    pc, gc = pred_root - pm, gt_root - gm
    yaw = np.arctan2(np.sum(pc[:, 0] * gc[:, 1] - pc[:, 1] * gc[:, 0]),
                     np.sum(pc[:, 0] * gc[:, 0] + pc[:, 1] * gc[:, 1]))
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), pm, gm


def align_yaw(pred_joints: np.ndarray, gt_joints: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """`pred_joints` (T, 22, 3) moved by `yaw_alignment` of its pelvis (joint 0) onto
    `gt_joints`' (T, 22, 3) over the `valid` (T,) frames; unchanged when no frame is valid."""
    if not valid.any():
        return pred_joints
    R, pm, gm = yaw_alignment(pred_joints[valid, 0], gt_joints[valid, 0])
    return (pred_joints - pm) @ R.T + gm


def _resolve_align(align: str, gt: dict[str, Any]) -> str:
    if align == "auto":
        meta = gt.get("metadata") or {}
        return "yaw" if isinstance(meta, dict) and meta.get("world") == "mocap" else "none"
    if align not in ("none", "yaw"):
        raise RoshiError(f"is {align!r}; use auto, none or yaw", field="--align")
    return align


def score_prediction(gt: dict[str, Any], pred: dict[str, Any], *, align: str = "auto",
                     tol_ns: int = DEFAULT_TOLERANCE_NS
                     ) -> tuple[MetricsReport, dict[str, np.ndarray]]:
    """Score a prediction against a ground truth (module docstring, step 4).

    gt: `synth.read_gt` dict (timestamps_ns, joints_world, scored_joints, fps,
    calibration_end_ns, floor_z, metadata); pred: `export.npz.read_export_npz` dict (or any dict
    with timestamps_ns (N,), joints_world (N, 22, 3) and optionally valid (N,)). Returns the
    `MetricsReport` and the curves for plotting (`TakeEval.curves`)."""
    t_gt = np.asarray(gt["timestamps_ns"], dtype=np.int64)
    keep = t_gt >= int(gt.get("calibration_end_ns", t_gt[0] if len(t_gt) else 0))
    t_gt = t_gt[keep]
    g = np.asarray(gt["joints_world"], dtype=np.float64)[keep]
    mask = np.asarray(gt.get("scored_joints", np.ones(smpl.NUM_JOINTS, bool)), dtype=bool)
    fps = float(gt["fps"])
    t_p = np.asarray(pred["timestamps_ns"], dtype=np.int64)
    p = np.asarray(pred["joints_world"], dtype=np.float64)
    valid = np.asarray(pred.get("valid", np.ones(len(t_p), bool)), dtype=bool)
    p = np.where(valid[:, None, None], p, np.nan)
    mode = _resolve_align(align, gt)
    idx, ok = match_nearest(t_p, t_gt, tol_ns)
    matched = p[idx] if len(p) else np.full_like(g, np.nan)
    if mode == "yaw":
        both = ok & np.isfinite(matched[:, 0]).all(-1) & np.isfinite(g[:, 0]).all(-1)
        if both.any():
            R, pm, gm = yaw_alignment(matched[both, 0], g[both, 0])
            p = (p - pm) @ R.T + gm
            matched = (matched - pm) @ R.T + gm
    report = evaluate_take(p, g, t_p, t_gt, fps, mask, tol_ns=tol_ns,
                           floor_z=float(gt.get("floor_z", 0.0)))
    err = np.linalg.norm(matched - g, axis=-1) * 100.0                  # (T, 22) cm
    err = np.where(ok[:, None], err, np.nan)
    curves: dict[str, np.ndarray] = {
        "t_s": (t_gt - (t_gt[0] if len(t_gt) else 0)) / 1e9}
    for name, joints in JOINT_GROUPS.items():
        cols = [j for j in joints if mask[j]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: unmatched frames
            curves[name] = (np.nanmean(err[:, cols], axis=1) if cols
                            else np.full(len(t_gt), np.nan))
    return report, curves


def save_oracle_result(session_dir: str | Path, gt: dict[str, Any], method: str = ORACLE
                       ) -> Path:
    """Save the ground truth as the session's pose result of `method` ("oracle": the ground
    truth's joints; "oracle-fk": its rotations and root with FK joints, `ORACLE_FK`)."""
    from roshi_engine.body.skeleton import Skeleton, skeleton_from_joints
    from roshi_engine.pose.result import PoseResult, save_pose_result, software_versions
    meta = gt.get("metadata") or {}
    try:
        skeleton = Skeleton.from_dict(meta["skeleton"])
    except (KeyError, TypeError, ValueError):
        skeleton = skeleton_from_joints(gt["joints_world"])
    T = len(gt["timestamps_ns"])
    joints = np.asarray(gt["joints_world"])
    if method == ORACLE_FK:
        from roshi_engine.body.fk import fk_numpy
        from roshi_engine.geometry.so3 import quat_to_matrix
        Tr = np.asarray(gt["T_world_root"], dtype=np.float64)
        joints, _ = fk_numpy(quat_to_matrix(Tr[:, :4]), Tr[:, 4:],
                             quat_to_matrix(np.asarray(gt["body_quats"], dtype=np.float64)),
                             skeleton.offsets_m)
    res = PoseResult(t_ns=gt["timestamps_ns"], body_quats=gt["body_quats"],
                     T_world_root=gt["T_world_root"], joints_world=joints,
                     contacts=np.zeros((T, 21), np.float32), valid=np.ones(T, bool),
                     skeleton=skeleton, method=method,
                     provenance={"format": "roshi-pose-provenance", "method": method,
                                 "params": {}, "note": "the ground truth (gt.npz) itself"
                                 + (" (rotations + root, FK joints)" if method == ORACLE_FK
                                    else ""),
                                 "software": software_versions(), "frames": T})
    return save_pose_result(session_dir, res)


# ----------------------------------------------------------------------------------------------
# datasets


def _is_session(p: Path) -> bool:
    return (p / "session.json").is_file() or (p / "gt.npz").is_file()


def _clip_seed(base: int, name: str) -> int:
    return int((int(base) * 1_000_003 + zlib.crc32(name.encode())) % (2 ** 31))


def _fmt_num(x: float) -> str:
    return f"{x:g}".replace(".", "p").replace("-", "m")


def synthesize_clips(clips: list[Path], work: Path, config: EvalConfig,
                     progress: ProgressFn | None = None) -> list[Path]:
    """Sessions for `clips` under `work` (cached: a folder with gt.npz is reused). Each is made in
    a temporary folder and renamed when complete, so an interrupted run leaves no half session."""
    from roshi_engine.evaluation.synth import SynthConfig, run_synth
    work.mkdir(parents=True, exist_ok=True)
    out: list[Path] = []
    for i, clip in enumerate(clips):
        seed = _clip_seed(config.seed, clip.name)
        name = f"{clip.stem}_n{_fmt_num(config.noise_scale)}_s{config.seed}"
        if config.max_duration_s is not None:
            name += f"_d{_fmt_num(config.max_duration_s)}"
        if config.calibration_s is not None:
            name += f"_c{_fmt_num(config.calibration_s)}"
        target = work / name
        if (target / "gt.npz").is_file():
            out.append(target)
            continue
        if target.exists():
            raise InputFileError("exists without gt.npz (an older, incomplete session?)",
                                 path=target, hint="delete it and run again")
        if progress is not None:
            progress(f"[{i + 1}/{len(clips)}] synthesising {clip.name} -> {target}")
        kw: dict[str, Any] = {"seed": seed, "noise_scale": float(config.noise_scale)}
        if config.calibration_s is not None:
            kw["calibration_s"] = float(config.calibration_s)
        tmp = work / f".{name}.partial"
        if tmp.exists():
            shutil.rmtree(tmp)
        run_synth(mocap=clip, session=tmp, duration_s=config.max_duration_s,
                  config=SynthConfig(**kw))
        tmp.rename(target)
        out.append(target)
    return out


def resolve_dataset(spec: str, config: EvalConfig, work: Path,
                    progress: ProgressFn | None = None) -> tuple[str, list[Path], list[str]]:
    """(label, session folders, notes) of a dataset spec (module docstring)."""
    if spec.startswith("bandai-namco:"):
        from roshi_engine.evaluation.dataset import resolve_split
        if config.mocap_root is None:
            raise RoshiError(f"{spec} needs --mocap-root (the folder holding dataset-1/ and "
                             "dataset-2/)", field="--mocap-root")
        clips = resolve_split(spec, config.mocap_root)
        split = spec.split(":", 1)[1]
        sessions = synthesize_clips(clips, work / split, config, progress)
        label = spec if config.noise_scale == 1.0 else f"{spec} (noise x{config.noise_scale:g})"
        return label, sessions, [f"{len(clips)} clips synthesised with noise_scale "
                                 f"{config.noise_scale:g}, cached in {work / split}"]
    p = Path(spec)
    if not p.is_dir():
        raise InputFileError("is neither a folder of sessions nor a split name "
                             "(bandai-namco:dev-mini, bandai-namco:dev, ...)", path=p,
                             field="DATASET")
    if (p / "gt.npz").is_file():
        return p.name, [p], []
    sessions = sorted(c for c in p.iterdir() if c.is_dir() and (c / "gt.npz").is_file())
    if not sessions:
        raise InputFileError("holds no session with gt.npz", path=p, field="DATASET",
                             hint="make one with roshi synth or roshi import optitrack")
    return p.name, sessions, []


# ----------------------------------------------------------------------------------------------
# running


def _ensure_calibrated(session: Path) -> str:
    """Calibrate when the session has no calibration version; returns a note ("" if it had)."""
    from roshi_engine.calibration.session_calibration import calibrate_session
    from roshi_engine.calibration.store import list_versions
    if list_versions(session):
        return ""
    try:
        out = calibrate_session(session)            # vision when the data allows it
    except RoshiError:
        out = calibrate_session(session, method="pose")
    return f"calibrated ({out.method}, v{out.version}, {out.status})"


def _run_method(session: Path, method: str, config: EvalConfig) -> tuple[Status, str]:
    from roshi_engine.pose.methods import MethodConfig, MethodUnavailable
    from roshi_engine.pose.process import process_sessions
    cfg = MethodConfig(device=config.device, prior_path=config.prior_path, seed=config.seed)
    try:
        outcomes = process_sessions([session], method, cfg, force=config.force)
    except MethodUnavailable as e:
        return "unavailable", str(e)
    except RoshiError as e:
        return "input_error", str(e)
    o = outcomes[0]
    if o.ok:
        return "ok", o.message
    if o.status == "input_error":
        return "input_error", o.message
    return "failed", o.message


def _method_unavailable(method: str) -> str | None:
    if method in PSEUDO_METHODS:
        return None
    try:
        from roshi_engine.pose.methods import MethodUnavailable, resolve_method
    except ImportError as e:  # pragma: no cover - pose package missing entirely
        return f"the pose package is not available ({e})"
    try:
        resolve_method(method)
    except MethodUnavailable as e:
        return str(e)
    except RoshiError as e:
        return str(e)
    return None


def evaluate_take_methods(session: Path, methods: tuple[str, ...], config: EvalConfig, *,
                          dataset: str = "", pred_dir: Path,
                          unavailable: dict[str, str] | None = None,
                          progress: ProgressFn | None = None) -> list[TakeEval]:
    """Every method on one session (module docstring, steps 1-4); one `TakeEval` per method."""
    from roshi_engine.evaluation.synth import read_gt
    from roshi_engine.export.npz import export_npz, read_export_npz
    take = session.name
    unavailable = unavailable or {}
    try:
        gt = read_gt(session / "gt.npz")
    except RoshiError as e:
        return [TakeEval(dataset, take, str(session), m, "input_error", str(e)) for m in methods]
    calib_note: str | None = None
    calib_error: str | None = None
    results: list[TakeEval] = []
    for method in methods:
        t0 = time.perf_counter()
        if method in unavailable:
            results.append(TakeEval(dataset, take, str(session), method, "unavailable",
                                    unavailable[method]))
            continue
        if progress is not None:
            progress(f"{dataset} {take}: {method}")
        try:
            if method in PSEUDO_METHODS:
                save_oracle_result(session, gt, method)
                status, msg = "ok", ""
            else:
                if calib_note is None and calib_error is None:
                    try:
                        calib_note = _ensure_calibrated(session)
                    except RoshiError as e:
                        calib_error = f"calibration failed: {e}"
                if calib_error is not None:
                    results.append(TakeEval(dataset, take, str(session), method, "input_error",
                                            calib_error))
                    continue
                status, msg = _run_method(session, method, config)
            if status != "ok":
                results.append(TakeEval(dataset, take, str(session), method, status, msg,
                                        seconds=time.perf_counter() - t0))
                continue
            out = pred_dir / take / f"{method}.npz"
            try:
                export_npz(session, out, fps=float(gt["fps"]), method=method)
            finally:
                if method in PSEUDO_METHODS:  # leave no pseudo-result in the user's session
                    from roshi_engine.pose.result import result_dir
                    shutil.rmtree(result_dir(session, method), ignore_errors=True)
            pred = read_export_npz(out)
            report, curves = score_prediction(gt, pred, align=config.align,
                                              tol_ns=config.tol_ns)
            st: Status = "ok" if report.num_scored_frames > 0 else "no_frames"
            note = msg if st == "ok" else "no ground-truth frame after the calibration " \
                                          "segment was matched by a valid prediction"
            results.append(TakeEval(dataset, take, str(session), method, st, note, report,
                                    time.perf_counter() - t0, curves))
        except RoshiError as e:
            results.append(TakeEval(dataset, take, str(session), method, "input_error", str(e),
                                    seconds=time.perf_counter() - t0))
        except Exception as e:  # noqa: BLE001 - one method's bug must not stop the table
            msg = " ".join(f"{type(e).__name__}: {e}".split())
            results.append(TakeEval(dataset, take, str(session), method, "failed", msg,
                                    seconds=time.perf_counter() - t0))
            if progress is not None:
                progress(traceback.format_exc().rstrip().splitlines()[-1])
    return results


def run_evaluation(datasets: list[str], config: EvalConfig = EvalConfig(), *,
                   progress: ProgressFn | None = None) -> EvalReport:
    """`roshi eval`: every method of `config.methods` on every take of every dataset; writes the
    report files when `config.out_dir` is set (`evaluation.report.write_report`)."""
    from roshi_engine.evaluation import report as report_mod
    if not datasets:
        raise RoshiError("give at least one DATASET", field="DATASET")
    methods = parse_methods(config.methods)
    if not np.isfinite(config.noise_scale) or config.noise_scale < 0:
        raise RoshiError("must be a number >= 0", field="--noise-scale")
    out = Path(config.out_dir) if config.out_dir is not None else None
    tmp_ctx = None
    if config.work_dir is not None:
        work = Path(config.work_dir)
    elif out is not None:
        work = out / "work"
    else:
        tmp_ctx = tempfile.TemporaryDirectory(prefix="roshi-eval-")
        work = Path(tmp_ctx.name)
    pred_root = (out / "predictions") if out is not None else work / "predictions"
    try:
        unavailable = {m: msg for m in methods if (msg := _method_unavailable(m)) is not None}
        evals: list[DatasetEval] = []
        for spec in datasets:
            label, sessions, notes = resolve_dataset(spec, config, work, progress)
            takes: list[TakeEval] = []
            for s in sessions:
                takes += evaluate_take_methods(s, methods, config, dataset=label,
                                               pred_dir=pred_root / _safe(label),
                                               unavailable=unavailable, progress=progress)
            evals.append(DatasetEval(label, tuple(takes), methods, tuple(notes)))
        rep = EvalReport(tuple(evals), methods, config)
        if out is not None:
            files = report_mod.write_report(rep, out, plots=config.plots)
            rep = EvalReport(rep.datasets, methods, config, files)
        return rep
    finally:
        if tmp_ctx is not None:
            tmp_ctx.cleanup()


def _safe(label: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


def report_json(rep: EvalReport) -> str:
    """One-line JSON of `EvalReport.to_dict` (NaN as null)."""
    return json.dumps(rep.to_dict(), allow_nan=False, default=str)
