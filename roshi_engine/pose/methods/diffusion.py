"""The diffusion pose methods: "egoallo" (the prior conditioned on the head trajectory only) and
"roshi" (the same prior guided by the IMU bone orientations), plus `egoallo_root` for imu-root.

Both (docs/prior.md, "Sampling and guidance"):
1. The head trajectory (`PoseInputs.T_world_cpf`) with its invalid frames filled (positions
   interpolated linearly, rotations by slerp, ends held) conditions the prior
   (`prior.conditioning.cpf_conditioning`, floor from `PoseInputs.floor_z`).
2. `prior.sampling.sample`: 30 steps, 128-frame windows with 32 frames of overlap, EgoAllo's
   update rule, seeded by `MethodConfig.seed`.
3. Guidance (`prior.guidance`) after each step and at the end, on the predicted local rotations;
   the root always follows the head, T_world_root = `body.fk.root_from_cpf(T_world_cpf,
   R_local, skeleton)`. "egoallo": EgoAllo's prior/smoothness/foot-skating terms and a floor
   term; "roshi": those plus the IMU terms (hips/knees/elbows, pelvis->shoulder chains,
   frame-to-frame change of the pelvis-relative rotations, pelvis and thigh orientations),
   invalid IMU samples dropping out.
4. Output (`PoseResult`): body_quats from the sampled R_local, the root from the CPF chain,
   joints by FK, contacts = the sampled contacts clipped to [0, 1], valid = head_valid,
   skeleton = `inputs.skeleton`, or, for an EgoAllo checkpoint (SMPL-H) with `smplh` given,
   the SMPL-H skeleton of the sampled betas (mean over frames).

Parameters (`MethodConfig.params`; unknown keys are an error): steps (30), window (128),
overlap (32), scheme ("egoallo" | "ddim"), sigma_scale (0.8), window_batch (4),
inner_iters (1) / post_iters (5) (guidance iterations after each step / at the end),
inner_from_step (10; the first step with inner guidance), chunk_frames (1024),
solve_frames (128), solver ("banded" | "block_jacobi"), lambda_initial (1e-3), weights (a dict
of `GuidanceWeights` overrides), smplh (path of an SMPL-H model npz, for EgoAllo checkpoints),
threads (1: torch's intra-op threads while the method runs; the many small tensor operations of
sampling and guidance run fastest on one thread of the 2-core CPU, see bench/pose_speed.py).
Defaults are chosen for the real-time goal on a 2-core CPU with the shipped small prior
(bench/pose_speed.py); EgoAllo's own are inner_iters=5 from step 0, post_iters=20.
"""

from __future__ import annotations

import time
from dataclasses import fields, replace
from typing import Any

import numpy as np

from roshi_engine.errors import InputFileError, RoshiError
from roshi_engine.pose.inputs import PoseInputs
from roshi_engine.pose.methods import MethodConfig
from roshi_engine.pose.result import PoseResult, base_provenance, make_pose_result

__all__ = [
    "DEFAULT_PARAMS",
    "EGOALLO_DEFAULTS",
    "run_egoallo",
    "run_roshi",
    "egoallo_root",
    "fill_head",
    "resolve_params",
]

DEFAULT_PARAMS: dict[str, Any] = {
    "steps": 30,
    "window": 128,
    "overlap": 32,
    "scheme": "egoallo",
    "sigma_scale": 0.8,
    "window_batch": 4,
    "inner_iters": 1,
    "inner_from_step": 10,
    "post_iters": 5,
    "chunk_frames": 1024,
    "solve_frames": 128,
    "solver": "banded",
    "lambda_initial": 1e-3,
    "weights": {},
    "smplh": None,
    "threads": 1,
}
"""The parameters of both methods and their defaults (module docstring)."""

EGOALLO_DEFAULTS: dict[str, Any] = {"inner_iters": 5, "inner_from_step": 0, "post_iters": 20}
"""EgoAllo's guidance schedule (pass as params to reproduce it exactly; slower)."""


def resolve_params(method: str, params: dict[str, Any]) -> dict[str, Any]:
    """Defaults + `params`, checked (RoshiError naming the parameter)."""
    from roshi_engine.pose.prior.guidance import GuidanceWeights
    unknown = sorted(set(params) - set(DEFAULT_PARAMS))
    if unknown:
        raise RoshiError(f"unknown parameter(s) {', '.join(unknown)} for pose method {method}; "
                         f"known: {', '.join(sorted(DEFAULT_PARAMS))}", field="params")
    p = {**DEFAULT_PARAMS, **params}
    ints = ("steps", "window", "overlap", "window_batch", "inner_iters", "inner_from_step",
            "post_iters", "chunk_frames", "solve_frames", "threads")
    for k in ints:
        try:
            v = int(p[k])
        except (TypeError, ValueError):
            raise RoshiError(f"must be an integer, not {p[k]!r}", field=f"params.{k}") from None
        if v < 0 or (k in ("steps", "window", "window_batch", "chunk_frames", "solve_frames",
                           "threads") and v < 1):
            raise RoshiError(f"must be positive, not {v}", field=f"params.{k}")
        p[k] = v
    if not 1 <= p["steps"] <= 1000:
        raise RoshiError(f"must be in 1..1000, not {p['steps']}", field="params.steps")
    if p["window"] < 2 or p["overlap"] >= p["window"]:
        raise RoshiError(f"need window >= 2 and overlap < window (got {p['window']}, "
                         f"{p['overlap']})", field="params.overlap")
    if p["scheme"] not in ("egoallo", "ddim"):
        raise RoshiError(f"must be egoallo or ddim, not {p['scheme']!r}", field="params.scheme")
    if p["solver"] not in ("banded", "block_jacobi"):
        raise RoshiError(f"must be banded or block_jacobi, not {p['solver']!r}",
                         field="params.solver")
    for k in ("sigma_scale", "lambda_initial"):
        try:
            p[k] = float(p[k])
        except (TypeError, ValueError):
            raise RoshiError(f"must be a number, not {p[k]!r}", field=f"params.{k}") from None
    if not isinstance(p["weights"], dict):
        raise RoshiError("must be a mapping of guidance weights", field="params.weights")
    names = {f.name for f in fields(GuidanceWeights)}
    bad = sorted(set(p["weights"]) - names)
    if bad:
        raise RoshiError(f"unknown guidance weight(s) {', '.join(bad)}; known: "
                         f"{', '.join(sorted(names))}", field="params.weights")
    p["weights"] = {k: float(v) for k, v in p["weights"].items()}
    return p


def fill_head(T_world_cpf: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, 7) head poses with the invalid frames filled: translation interpolated linearly and
    rotation by slerp between the nearest valid frames; before the first / after the last valid
    frame the nearest valid pose is held. Needs at least one valid frame."""
    from roshi_engine.geometry.so3 import quat_canonical, quat_normalize, quat_slerp
    T_world_cpf = np.asarray(T_world_cpf, np.float64)
    valid = np.asarray(valid, bool) & np.all(np.isfinite(T_world_cpf), axis=-1)
    idx = np.flatnonzero(valid)
    if idx.size == 0:
        raise ValueError("no valid head pose")
    out = T_world_cpf.copy()
    if idx.size == len(valid):
        return out
    n = np.arange(len(valid))
    q = quat_normalize(T_world_cpf[idx, :4])
    # consistent hemisphere along the take
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    hi = np.clip(np.searchsorted(idx, n), 1, max(idx.size - 1, 1))
    lo = hi - 1
    if idx.size == 1:
        out[:] = T_world_cpf[idx[0]]
        return out
    i0, i1 = idx[lo], idx[hi]
    u = np.clip((n - i0) / np.maximum(i1 - i0, 1), 0.0, 1.0)
    for k in range(3):
        out[:, 4 + k] = np.interp(n, idx, T_world_cpf[idx, 4 + k])
    qi = quat_slerp(q[lo], q[hi], u)
    bad = ~valid
    out[bad, :4] = quat_canonical(qi[bad])
    return out


def _weights(method: str, overrides: dict[str, float]):
    from roshi_engine.pose.prior.guidance import EGOALLO_WEIGHTS, ROSHI_WEIGHTS
    base = ROSHI_WEIGHTS if method == "roshi" else EGOALLO_WEIGHTS
    return replace(base, **overrides)


def _device(name: str):
    import torch
    if name == "cuda" and not torch.cuda.is_available():
        raise RoshiError("device cuda was asked for but torch sees no CUDA GPU", field="device",
                         hint="use --device cpu")
    return torch.device(name)


def _run(inputs: PoseInputs, config: MethodConfig, method: str) -> PoseResult:
    import torch

    from roshi_engine.body.fk import root_from_cpf
    from roshi_engine.geometry.so3 import quat_to_matrix
    from roshi_engine.pose.prior.checkpoint import load_prior
    from roshi_engine.pose.prior.conditioning import cpf_conditioning
    from roshi_engine.pose.prior.guidance import GuidanceConfig, guide_sequence, make_targets
    from roshi_engine.pose.prior.layout import pack_x, unpack_x
    from roshi_engine.pose.prior.sampling import SamplerConfig, sample

    t_start = time.perf_counter()
    p = resolve_params(method, dict(config.params))
    T = len(inputs)
    where = inputs.session_dir or None
    if T == 0:
        raise InputFileError("has no frames to process", path=where)
    head_valid = np.asarray(inputs.head_valid, bool)
    if not head_valid.any():
        raise InputFileError("has no valid head pose; the diffusion methods need the head "
                             "trajectory", path=where, hint="import Aria/MPS data")
    dev = _device(config.device)
    config.report(0.0, "loading the prior")
    prior = load_prior(config.prior_path, device=str(dev))
    model = prior.model
    cfg = prior.config
    Tc = fill_head(inputs.T_world_cpf, head_valid)

    smplh = None
    if p["smplh"] is not None and prior.skeleton_kind == "smplh":
        from roshi_engine.body.smplh import SmplhModel
        smplh = SmplhModel.load(p["smplh"])
    skeleton = inputs.skeleton

    weights = _weights(method, p["weights"])
    gcfg = GuidanceConfig(weights=weights, inner_iters=p["inner_iters"],
                          post_iters=p["post_iters"], inner_from_step=p["inner_from_step"],
                          lambda_initial=p["lambda_initial"], chunk_frames=p["chunk_frames"],
                          solve_frames=p["solve_frames"], solver=p["solver"])
    scfg = SamplerConfig(steps=p["steps"], window=p["window"], overlap=p["overlap"],
                         scheme=p["scheme"], sigma_scale=p["sigma_scale"],
                         window_batch=p["window_batch"])
    imu = method == "roshi"

    def targets_for(sk):
        return make_targets(Tc, sk, inputs.floor_z,
                            R_world_B=inputs.R_world_B if imu else None,
                            bone_valid=inputs.bone_valid if imu else None,
                            dtype=torch.float32, device=dev)

    state = {"skeleton": skeleton, "targets": targets_for(skeleton)}

    def current_targets(x0: torch.Tensor):
        if smplh is not None:
            betas = unpack_x(x0[None], cfg, project=False)["betas"][0].mean(0)
            sk = smplh.skeleton(betas.detach().cpu().double().numpy())
            state["skeleton"], state["targets"] = sk, targets_for(sk)
        return state["targets"]

    def guided(x0: torch.Tensor, iters: int) -> torch.Tensor:
        if iters <= 0:
            return x0
        tg = current_targets(x0)
        parts = unpack_x(x0[None], cfg, project=False)     # the sampler projected x0 already
        R = parts["R_local"][0]
        R_new = guide_sequence(R, parts["contacts"][0], tg, gcfg, iters, R_init=R)
        return pack_x(parts["betas"], R_new[None], parts["contacts"], cfg,
                      hands=parts.get("hands"))[0]

    def inner(x0: torch.Tensor, step: int) -> torch.Tensor:
        if step < gcfg.inner_from_step:
            return x0
        return guided(x0, gcfg.inner_iters)

    def post(x: torch.Tensor) -> torch.Tensor:
        return guided(x, gcfg.post_iters)

    Tc_t = torch.as_tensor(Tc, dtype=torch.float32, device=dev)
    cond = cpf_conditioning(Tc_t[None], float(inputs.floor_z))[0]
    x = sample(model, cond, scfg, seed=int(config.seed),
               guide_inner=inner if gcfg.inner_iters > 0 else None,
               guide_post=post if gcfg.post_iters > 0 else None,
               progress=lambda f, m: config.report(0.02 + 0.95 * f, m),
               check_cancel=config.check_cancel)
    config.report(0.98, "forward kinematics")
    current_targets(x)
    skeleton = state["skeleton"]
    parts = unpack_x(x[None], cfg, project=True)
    R_local = parts["R_local"][0].detach().cpu().double().numpy()
    contacts = parts["contacts"][0].detach().cpu().double().numpy()
    T_root = root_from_cpf(Tc, R_local, skeleton)
    elapsed = time.perf_counter() - t_start
    prov = base_provenance(inputs, method, config, params=p, prior={
        "path": prior.path, "sha256": prior.sha256, "kind": prior.kind,
        "name": prior.card.get("name"), "skeleton_kind": prior.skeleton_kind})
    duration = inputs.duration_s
    prov.update({
        "sampler": {"steps": scfg.steps, "window": scfg.window, "overlap": scfg.overlap,
                    "scheme": scfg.scheme, "sigma_scale": scfg.sigma_scale},
        "guidance": {"inner_iters": gcfg.inner_iters, "inner_from_step": gcfg.inner_from_step,
                     "post_iters": gcfg.post_iters, "weights": weights.to_dict(),
                     "imu": imu},
        "steps": scfg.steps,
        "guidance_iterations": {"inner": gcfg.inner_iters, "post": gcfg.post_iters},
        "seed": int(config.seed),
        "head_filled_frames": int(np.count_nonzero(~head_valid)),
        "processing_s": round(elapsed, 3),
        "real_time_factor": round(elapsed / duration, 4) if duration > 0 else None,
        "skeleton_source": skeleton.source,
    })
    run_inputs = inputs if skeleton is inputs.skeleton else replace(inputs, skeleton=skeleton)
    result = make_pose_result(run_inputs, method=method,
                              R_world_root=quat_to_matrix(T_root[:, :4]),
                              t_world_root=T_root[:, 4:], R_local=R_local, valid=head_valid,
                              contacts=contacts, provenance=prov)
    config.report(1.0, "done")
    return result


def _run_threads(inputs: PoseInputs, config: MethodConfig, method: str) -> PoseResult:
    """`_run` with torch's intra-op threads set to params["threads"] (default 1) meanwhile."""
    import torch
    threads = resolve_params(method, dict(config.params))["threads"]
    before = torch.get_num_threads()
    if threads != before:
        torch.set_num_threads(threads)
    try:
        return _run(inputs, config, method)
    finally:
        if threads != before:
            torch.set_num_threads(before)


def run_egoallo(inputs: PoseInputs, config: MethodConfig | None = None) -> PoseResult:
    """EgoAllo: the prior conditioned on the head trajectory, EgoAllo's guidance terms only."""
    return _run_threads(inputs, config or MethodConfig(), "egoallo")


def run_roshi(inputs: PoseInputs, config: MethodConfig | None = None) -> PoseResult:
    """RoSHI: the prior conditioned on the head trajectory and guided by the IMU bones."""
    return _run_threads(inputs, config or MethodConfig(), "roshi")


def egoallo_root(inputs: PoseInputs, config: MethodConfig | None = None) -> np.ndarray:
    """(T, 7) T_world_root of the "egoallo" method on `inputs` (for imu-root)."""
    return run_egoallo(inputs, config).T_world_root


METHODS = {"egoallo": run_egoallo, "roshi": run_roshi}
"""Method name -> entry point (the registry's lookup table for this module)."""
