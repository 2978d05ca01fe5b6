"""Training the motion prior (`roshi prior train`): x0-prediction diffusion on BVH mocap windows.

Per step: a batch of windows (`data.WindowSampler`), a noise level t ~ U{0..999} per window,
x_t = sqrt(alpha_bar[t]) x0 + sqrt(1 - alpha_bar[t]) eps (cosine schedule, `schedule`), the
denoiser predicts x0; the loss is EgoAllo's (`training_loss.TrainingLossComputer`): per modality
the masked mean squared error, each window weighted by w(t) = alpha_bar/(1 - alpha_bar) scaled to
1 at t = 0 (x 0.99 + 0.01, "emulate eps prediction"), betas weighted per coefficient by 1/(i+1);
total = 1.0 rotations + 0.1 contacts + 0.1 betas (+ 0.01 hands). AdamW (weight decay 1e-4),
linear warm-up then cosine decay to `min_lr_fraction` over `steps` (with `minutes`, over
whichever of the steps or the time budget runs out first), gradient-norm clip 1.0; float32.

The output folder holds the prior (`prior.safetensors` + `prior.json`, `checkpoint.save_prior`),
`optimizer.safetensors` (AdamW state + the random generators), `train_state.json` (step, sampler
state, configs, loss history) and `train_log.jsonl` (one line per logged step). A checkpoint is
written every `checkpoint_every` steps, at the end, when `minutes` run out and on Ctrl-C;
`resume=True` continues from it exactly (same batches, same noise, same weights as one
uninterrupted run; with `minutes` the learning rate depends on wall time, so only the data and
noise streams are exact).
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from roshi_engine.errors import InputFileError
from roshi_engine.pose.prior.checkpoint import PRIOR_WEIGHTS, _read_safetensors, save_prior
from roshi_engine.pose.prior.config import DenoiserConfig, config_by_name
from roshi_engine.pose.prior.data import (TrainingData, WindowSampler, load_or_build_cache,
                                          select_clips)
from roshi_engine.pose.prior.denoiser import Denoiser, count_parameters
from roshi_engine.pose.prior.layout import modality_dims
from roshi_engine.pose.prior.schedule import cosine_alpha_bar

__all__ = ["TrainConfig", "TrainSummary", "loss_weight_t", "denoising_loss", "train_prior",
           "train_on_data", "OPTIMIZER_FILE", "STATE_FILE", "LOG_FILE", "CACHE_FILE"]

OPTIMIZER_FILE = "optimizer.safetensors"
STATE_FILE = "train_state.json"
LOG_FILE = "train_log.jsonl"
CACHE_FILE = "train_data.npz"


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters (saved in train_state.json and the model card)."""

    steps: int = 3000
    """Planned optimiser steps (the learning-rate schedule spans them)."""
    batch_size: int = 32
    """Windows per step."""
    window: int = 128
    """Frames per window (EgoAllo's 128)."""
    learning_rate: float = 5e-4
    """Peak AdamW learning rate (EgoAllo: 1e-4 over millions of steps; higher for a short run)."""
    weight_decay: float = 1e-4
    warmup_steps: int = 150
    min_lr_fraction: float = 0.1
    """The cosine decay ends at this fraction of the peak."""
    max_grad_norm: float = 1.0
    checkpoint_every: int = 250
    log_every: int = 10
    mirror_prob: float = 0.5
    yaw_augment: bool = True
    seed: int = 0
    loss_weights: dict = field(default_factory=lambda: {
        "betas": 0.1, "body_rotmats": 1.0, "contacts": 0.1, "hand_rotmats": 0.01})
    """Per-modality loss weights (EgoAllo's TrainingLossConfig)."""

    def lr_at(self, step: int, progress: float | None = None) -> float:
        """Learning rate of optimiser step `step` (0-based): linear warm-up over `warmup_steps`,
        then a cosine from the peak to `min_lr_fraction` of it. The cosine's position is the
        step's share of `steps` after the warm-up, or `progress` (0..1) when given (the time
        budget's share used, with `minutes`)."""
        if step < self.warmup_steps:
            return self.learning_rate * (step + 1) / self.warmup_steps
        span = max(1, self.steps - self.warmup_steps)
        u = min(1.0, (step - self.warmup_steps) / span)
        if progress is not None:
            u = min(1.0, max(u, progress))
        f = self.min_lr_fraction + (1 - self.min_lr_fraction) * 0.5 * (1 + math.cos(math.pi * u))
        return self.learning_rate * f


@dataclass(frozen=True)
class TrainSummary:
    """What a training run did."""

    out_dir: str
    step: int
    steps: int
    loss: float
    """Mean loss over the last logging window."""
    elapsed_s: float
    steps_per_s: float
    num_parameters: int
    clips: int
    frames: int
    stopped: str
    """"done", "time" (minutes ran out) or "interrupted"."""

    def lines(self) -> list[str]:
        return [f"prior: {self.out_dir} (step {self.step}/{self.steps}, {self.stopped})",
                f"loss {self.loss:.5f}, {self.steps_per_s:.2f} steps/s, {self.elapsed_s / 60:.1f} min, "
                f"{self.num_parameters / 1e6:.2f} M parameters, {self.clips} clips / {self.frames} frames"]


def loss_weight_t(alpha_bar: torch.Tensor) -> torch.Tensor:
    """(1000,) EgoAllo's per-level weights: alpha_bar/(1-alpha_bar), 1 at level 0, floor 0.01."""
    w = alpha_bar / (1.0 - alpha_bar)
    return (w / w[0] * 0.99 + 0.01).to(torch.float32)


_BETA_COEFF = torch.tensor([1.0 / (i + 1) for i in range(16)])


def denoising_loss(pred: torch.Tensor, x0: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor,
                   cfg: DenoiserConfig, loss_weights: dict) -> tuple[torch.Tensor, dict[str, float]]:
    """(total loss, {modality: term}) of predicted vs true x0 (B, T, x_dim), mask (B, T),
    per-window weight (B,) (EgoAllo's weight_and_mask_loss)."""
    dims = modality_dims(cfg)
    m = mask.to(pred.dtype)
    denom = m.sum().clamp_min(1.0)
    terms: dict[str, torch.Tensor] = {}
    for k, p, q in zip(dims, torch.split(pred, list(dims.values()), -1),
                       torch.split(x0, list(dims.values()), -1)):
        se = (p - q) ** 2
        if k == "betas":
            se = se * _BETA_COEFF.to(se.dtype)
        if k == "hand_rotmats":
            # EgoAllo: supervise hands only in windows where they move; denominator >= 256
            moves = ((q - q[:, :1]).abs().sum(-1) * m).sum(-1) > 1e-5
            mh = m * moves[:, None].to(m.dtype)
            terms[k] = ((se.mean(-1) * mh).sum(-1) * weight).sum() / mh.sum().clamp_min(256.0)
            continue
        terms[k] = ((se.mean(-1) * m).sum(-1) * weight).sum() / denom
    total = sum(terms[k] * float(loss_weights.get(k, 0.0)) for k in terms)
    out = {k: float(v.detach()) for k, v in terms.items()}
    # unweighted rotation-matrix MSE over real frames (a readable learning curve)
    rot = slice(16, 16 + 189)
    se = ((pred[..., rot] - x0[..., rot]) ** 2).mean(-1)
    out["rot_mse"] = float(((se * m).sum() / denom).detach())
    return total, out


def _save_optimizer(path: Path, opt: torch.optim.Optimizer, gen: torch.Generator) -> None:
    from safetensors.torch import save as st_save
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    for idx, st in sd["state"].items():
        for name, v in st.items():
            tensors[f"state.{idx}.{name}"] = torch.as_tensor(v).detach().cpu().contiguous()
    tensors["rng.noise"] = gen.get_state().contiguous()
    tensors["rng.torch"] = torch.get_rng_state().contiguous()
    meta = {"param_groups": json.dumps(sd["param_groups"])}
    blob = st_save(tensors, metadata=meta)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(blob)
    os.replace(tmp, path)


def _load_optimizer(path: Path, opt: torch.optim.Optimizer, gen: torch.Generator) -> None:
    tensors, meta = _read_safetensors(path)
    state: dict[int, dict[str, torch.Tensor]] = {}
    for k, v in tensors.items():
        if k.startswith("state."):
            _, idx, name = k.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": json.loads(meta["param_groups"])})
    gen.set_state(tensors["rng.noise"])
    torch.set_rng_state(tensors["rng.torch"])


def _fmt_eta(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    s = int(seconds)
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def train_on_data(data: TrainingData, out_dir: str | Path, *, cfg: DenoiserConfig,
                  train: TrainConfig = TrainConfig(), minutes: float | None = None,
                  resume: bool = False, card: dict | None = None,
                  log: Callable[[str], None] = print,
                  should_stop: Callable[[], bool] | None = None) -> TrainSummary:
    """Train (or resume) a prior on cached `data` into `out_dir` (module docstring)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state_path = out / STATE_FILE
    if state_path.exists() and not resume:
        raise InputFileError("already holds a training run", path=out, field="--out",
                             hint="pass --resume to continue it, or choose another --out")
    torch.manual_seed(train.seed)
    gen = torch.Generator().manual_seed(train.seed + 1)
    model = Denoiser(cfg)
    opt = torch.optim.AdamW(model.parameters(), lr=train.learning_rate,
                            weight_decay=train.weight_decay)
    sampler = WindowSampler(data, cfg, window=train.window, mirror_prob=train.mirror_prob,
                            yaw_augment=train.yaw_augment, seed=train.seed)
    step = 0
    history: list[dict] = []
    elapsed_before = 0.0
    if resume and state_path.exists():
        st = json.loads(state_path.read_text())
        if DenoiserConfig.from_dict(st["config"]) != cfg:
            raise InputFileError("holds a run with another denoiser config", path=state_path,
                                 field="config", hint="use the same --config as the first run")
        if st.get("data_key") != data.meta.get("key"):
            log("warning: the training clips differ from the first run's")
        state, _ = _read_safetensors(out / PRIOR_WEIGHTS)
        model.load_state_dict(state, strict=True)
        _load_optimizer(out / OPTIMIZER_FILE, opt, gen)
        sampler.set_state(st["sampler"])
        step = int(st["step"])
        history = list(st.get("history", []))
        elapsed_before = float(st.get("elapsed_s", 0.0))
        with open(out / LOG_FILE, "w") as f:      # drop lines logged after the checkpoint
            f.writelines(json.dumps(rec) + "\n" for rec in history)
        log(f"resumed at step {step}")
    elif resume:
        log(f"nothing to resume in {out}; starting a new run")
    model.train()
    alpha_bar = cosine_alpha_bar().to(torch.float32)
    w_t = loss_weight_t(cosine_alpha_bar())
    n_params = count_parameters(model)
    log(f"training {cfg.name} prior ({n_params / 1e6:.2f} M parameters) on {data.num_clips} clips "
        f"/ {data.num_frames} frames; batch {train.batch_size} x {train.window} frames, "
        f"{train.steps} steps, {torch.get_num_threads()} threads")
    card = dict(card or {})

    def checkpoint(loss_now: float) -> None:
        c = dict(card)
        c.update({"config": cfg.name, "steps": step, "steps_planned": train.steps,
                  "final_loss": loss_now, "clips": data.num_clips, "frames": data.num_frames,
                  "train": asdict(train)})
        c.setdefault("skeleton_kind", "default")
        save_prior(model, cfg, out, c)
        _save_optimizer(out / OPTIMIZER_FILE, opt, gen)
        st = {"step": step, "steps": train.steps, "config": cfg.to_dict(), "train": asdict(train),
              "sampler": sampler.state(), "data_key": data.meta.get("key"),
              "data_cache": data.path, "elapsed_s": elapsed_before + (time.monotonic() - t_start),
              "history": history}
        tmp = state_path.with_name(state_path.name + ".tmp")
        tmp.write_text(json.dumps(st))
        os.replace(tmp, state_path)

    t_start = time.monotonic()
    deadline = None if minutes is None else t_start + 60.0 * minutes
    budget_s = None if minutes is None else elapsed_before + 60.0 * minutes
    win_loss: list[float] = []
    win_terms: dict[str, list[float]] = {}
    t_win, step_win = time.monotonic(), step
    stopped = "done"
    last_loss = history[-1]["loss"] if history else float("nan")
    steps_per_s = float("nan")
    logf = open(out / LOG_FILE, "a")
    try:
        while step < train.steps:
            if deadline is not None and time.monotonic() >= deadline:
                stopped = "time"
                break
            if should_stop is not None and should_stop():
                stopped = "interrupted"
                break
            progress = None
            if budget_s is not None:   # time-aware decay: reach the floor when minutes run out
                progress = (elapsed_before + time.monotonic() - t_start) / budget_s
            lr = train.lr_at(step, progress)
            for g in opt.param_groups:
                g["lr"] = lr
            x0, cond, mask = sampler.sample(train.batch_size)
            t = torch.randint(0, alpha_bar.shape[0], (train.batch_size,), generator=gen)
            eps = torch.randn(x0.shape, generator=gen)
            ab = alpha_bar[t][:, None, None]
            x_t = ab.sqrt() * x0 + (1.0 - ab).sqrt() * eps
            pred = model(x_t, t, cond, mask)
            loss, terms = denoising_loss(pred, x0, mask, w_t[t], cfg, train.loss_weights)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), train.max_grad_norm)
            opt.step()
            step += 1
            win_loss.append(float(loss.detach()))
            for k, v in terms.items():
                win_terms.setdefault(k, []).append(v)
            if step % train.log_every == 0 or step == train.steps:
                now = time.monotonic()
                steps_per_s = (step - step_win) / max(now - t_win, 1e-9)
                last_loss = float(np.mean(win_loss))
                rec = {"step": step, "loss": last_loss, "lr": lr, "steps_per_s": steps_per_s,
                       "elapsed_s": elapsed_before + now - t_start,
                       **{k: float(np.mean(v)) for k, v in win_terms.items()}}
                history.append(rec)
                logf.write(json.dumps(rec) + "\n")
                logf.flush()
                eta = (train.steps - step) / steps_per_s if steps_per_s > 0 else float("inf")
                if deadline is not None:
                    eta = min(eta, max(0.0, deadline - now))
                log(f"step {step}/{train.steps}  loss {last_loss:.5f}  "
                    f"(rot {rec.get('body_rotmats', 0):.5f}, contacts {rec.get('contacts', 0):.5f}, "
                    f"rot mse {rec.get('rot_mse', 0):.4f})  "
                    f"lr {lr:.2e}  {steps_per_s:.2f} it/s  ETA {_fmt_eta(eta)}")
                win_loss, win_terms = [], {}
                t_win, step_win = now, step
            if step % train.checkpoint_every == 0 and step < train.steps:
                checkpoint(last_loss)
    except KeyboardInterrupt:
        stopped = "interrupted"
    finally:
        logf.close()
    if win_loss:
        last_loss = float(np.mean(win_loss))
    checkpoint(last_loss)
    elapsed = time.monotonic() - t_start
    log(f"checkpoint written to {out} at step {step} ({stopped})")
    return TrainSummary(out_dir=str(out), step=step, steps=train.steps, loss=last_loss,
                        elapsed_s=elapsed_before + elapsed,
                        steps_per_s=steps_per_s, num_parameters=n_params,
                        clips=data.num_clips, frames=data.num_frames, stopped=stopped)


def train_prior(bvh_dirs: Sequence[str | Path], out_dir: str | Path, *, config: str = "small",
                train: TrainConfig = TrainConfig(), minutes: float | None = None,
                resume: bool = False, split_file: str | Path | None = None,
                include: Sequence[str] = (), exclude: Sequence[str] = (),
                exclude_styles: Sequence[str] = (), cache: str | Path | None = None,
                threads: int | None = None, log: Callable[[str], None] = print) -> TrainSummary:
    """`roshi prior train`: select the training clips (`data.select_clips`: the split file's
    "train" list, else the Bandai Namco benchmark split's train part), build or reuse the cache
    (default `out_dir`/train_data.npz), then `train_on_data`."""
    if threads is not None:
        torch.set_num_threads(int(threads))
    cfg = config_by_name(config)
    clips = select_clips(bvh_dirs, split_file=split_file, include=include, exclude=exclude,
                         exclude_styles=exclude_styles)
    cache_path = Path(cache) if cache is not None else Path(out_dir) / CACHE_FILE
    data = load_or_build_cache(clips, cache_path, log=log)
    card = {
        "name": f"roshi {config} motion prior",
        "training_data": "BVH mocap: " + ", ".join(str(d) for d in bvh_dirs)
                         + (f" (split {split_file})" if split_file else " (benchmark train split)"),
        "license": "weights derived from the training data: check its license (Bandai Namco "
                   "Research motion datasets: CC BY-NC 4.0)",
        "skeleton_kind": "default",
    }
    return train_on_data(data, out_dir, cfg=cfg, train=train, minutes=minutes, resume=resume,
                         card=card, log=log)
