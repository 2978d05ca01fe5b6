"""Motion-prior checkpoints: roshi priors and EgoAllo checkpoint folders.

Formats (docs/prior.md):
- roshi prior, a folder with `prior.safetensors` (the `Denoiser` state dict, float32; metadata
  {"format": "roshi-prior"}) and `prior.json` {"format": "roshi-prior", "format_version": 1,
  "config": DenoiserConfig.to_dict(), "card": {...}, "skeleton_kind": "default"|"smplh",
  "sha256": of prior.safetensors, "num_parameters"}; optionally `MODEL_CARD.md`.
- EgoAllo checkpoint: a folder with `model.safetensors` (HF accelerate's save of
  `EgoDenoiser.state_dict()`) and `model_config.yaml` (`yaml.dump(EgoDenoiserConfig)`, a python
  object tag) in the same folder or its parent (the release's layout:
  `egoallo_checkpoint_april13/checkpoints_3000000/model.safetensors` +
  `egoallo_checkpoint_april13/model_config.yaml`); the experiment folder itself is accepted too
  (its highest `checkpoints_N/`). The YAML is parsed with a SafeLoader that reads python tags as
  plain data (nothing is constructed or imported); keys must match exactly (strict loading).

`load_prior(None)` loads the shipped prior (`SHIPPED_PRIOR_DIR`, roshi_engine/pose/data/).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml

from roshi_engine.errors import InputFileError
from roshi_engine.pose.prior.config import DenoiserConfig
from roshi_engine.pose.prior.denoiser import Denoiser, count_parameters

__all__ = [
    "SHIPPED_PRIOR_DIR",
    "PRIOR_WEIGHTS",
    "PRIOR_JSON",
    "FORMAT",
    "Prior",
    "load_prior",
    "save_prior",
    "read_egoallo_config",
    "egoallo_state_dict_config",
    "file_sha256",
    "prior_info",
]

SHIPPED_PRIOR_DIR: Path = Path(__file__).resolve().parents[1] / "data"
"""Folder of the prior shipped with roshi (prior.safetensors + prior.json + MODEL_CARD.md)."""
PRIOR_WEIGHTS = "prior.safetensors"
PRIOR_JSON = "prior.json"
FORMAT = "roshi-prior"
FORMAT_VERSION = 1

_EGOALLO_CARD = {
    "name": "EgoAllo motion prior",
    "source": "brentyi/egoallo (egoallo_checkpoint_april13)",
    "training_data": "AMASS (SMPL-H)",
    "license": "weights trained on AMASS: non-commercial research use; SMPL-H needs registration",
    "skeleton_kind": "smplh",
}


@dataclass
class Prior:
    """A loaded prior: the denoiser in eval mode and what it is."""

    config: DenoiserConfig
    model: Denoiser
    path: str
    """The folder the prior came from."""
    sha256: str
    """sha256 of the weights file (provenance)."""
    card: dict = field(default_factory=dict)
    """Model card: name, training data, license, training figures."""
    skeleton_kind: str = "default"
    """"default" (roshi's default skeleton, betas zero) or "smplh" (EgoAllo, SMPL-H betas)."""
    kind: str = "roshi"
    """"roshi" or "egoallo" (the checkpoint format)."""


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# EgoAllo YAML
# --------------------------------------------------------------------------------------------


class _TagStrippingLoader(yaml.SafeLoader):
    """SafeLoader that reads any unknown tag (python/object:..., python/tuple, ...) as the plain
    mapping, sequence or scalar under it: nothing is imported or constructed."""


def _plain(loader: yaml.SafeLoader, tag_suffix: str, node: yaml.Node) -> Any:
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_TagStrippingLoader.add_multi_constructor("tag:yaml.org,2002:python/", _plain)
_TagStrippingLoader.add_multi_constructor("!", _plain)


_EGOALLO_REQUIRED = {
    "positional_encoding": "rope",
    "noise_conditioning": "token",
    "xattn_mode": "kv_from_cond_q_from_x",
    "cond_param": "ours",
    "include_canonicalized_cpf_rotation_in_cond": True,
    "include_hand_positions_cond": False,
}


def read_egoallo_config(path: str | Path) -> DenoiserConfig:
    """`DenoiserConfig` from EgoAllo's model_config.yaml (parsed safely). Raises InputFileError
    for a config roshi's denoiser does not implement (other positional encodings, FiLM noise
    conditioning, other conditioning parameterisations, hand-position conditioning)."""
    try:
        doc = yaml.load(Path(path).read_text(), Loader=_TagStrippingLoader)  # noqa: S506 (safe)
    except (OSError, yaml.YAMLError) as err:
        raise InputFileError(f"cannot read the EgoAllo model config: {err}", path=path) from None
    if not isinstance(doc, dict):
        raise InputFileError("is not a mapping of EgoDenoiserConfig fields", path=path)
    for k, want in _EGOALLO_REQUIRED.items():
        if k in doc and doc[k] != want:
            raise InputFileError(f"EgoAllo option {k}={doc[k]!r} is not supported (roshi implements "
                                 f"{want!r})", path=path, field=k)
    d = dict(doc)
    if "fourier_enc_freqs" in d:
        d["fourier_freqs"] = d.pop("fourier_enc_freqs")
    d.setdefault("include_hands", True)
    d["mask_self_attention"] = False
    d["name"] = "egoallo"
    try:
        return DenoiserConfig.from_dict(d)
    except (TypeError, ValueError) as err:
        raise InputFileError(f"bad EgoAllo model config: {err}", path=path) from None


def egoallo_state_dict_config(state: dict[str, torch.Tensor]) -> dict[str, int]:
    """Sizes read off an EgoAllo state dict (d_latent, layers, hands) for error messages."""
    enc = {int(k.split(".")[1]) for k in state if k.startswith("encoder_layers.")}
    dec = {int(k.split(".")[1]) for k in state if k.startswith("decoder_layers.")}
    w = state.get("latent_from_cond.weight")
    return {"d_latent": int(w.shape[0]) if w is not None else -1,
            "encoder_layers": len(enc), "decoder_layers": len(dec),
            "include_hands": int(any(k.startswith("encoders.hand_rotmats") for k in state))}


# --------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------


def _read_safetensors(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    from safetensors import safe_open
    try:
        with safe_open(str(path), framework="pt") as f:  # type: ignore[no-untyped-call]
            meta = f.metadata() or {}
            return {k: f.get_tensor(k) for k in f.keys()}, meta
    except (OSError, ValueError, RuntimeError) as err:
        raise InputFileError(f"cannot read safetensors weights: {err}", path=path) from None


def _strip_prefix(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    for prefix in ("module.", "_orig_mod.", "model."):
        if state and all(k.startswith(prefix) for k in state):
            state = {k[len(prefix):]: v for k, v in state.items()}
    return state


def _build(cfg: DenoiserConfig, state: dict[str, torch.Tensor], where: Path, device: str) -> Denoiser:
    model = Denoiser(cfg)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        parts = []
        if missing:
            parts.append(f"{len(missing)} missing (e.g. {', '.join(missing[:3])})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected (e.g. {', '.join(unexpected[:3])})")
        raise InputFileError(f"weights do not match the {cfg.name} denoiser config: "
                             + "; ".join(parts), path=where, field="state_dict")
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise InputFileError(f"tensor {k} has shape {tuple(state[k].shape)}, the config needs "
                                 f"{tuple(v.shape)}", path=where, field=k)
    model.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    return model.to(device).eval()


def _find_egoallo(folder: Path) -> tuple[Path, Path] | None:
    """(model.safetensors, model_config.yaml) of an EgoAllo checkpoint folder, or None."""
    if (folder / "model.safetensors").is_file():
        for cfg in (folder / "model_config.yaml", folder.parent / "model_config.yaml"):
            if cfg.is_file():
                return folder / "model.safetensors", cfg
        return None
    if (folder / "model_config.yaml").is_file():
        ckpts = [p for p in folder.glob("checkpoints_*") if (p / "model.safetensors").is_file()]

        def num(p: Path) -> int:
            tail = p.name.partition("_")[2]
            return int(tail) if tail.isdigit() else -1
        if ckpts:
            best = max(ckpts, key=num)
            return best / "model.safetensors", folder / "model_config.yaml"
    return None


def load_prior(path: str | Path | None = None, *, device: str = "cpu") -> Prior:
    """Load a prior: a roshi prior folder (prior.safetensors + prior.json), an EgoAllo checkpoint
    folder (model.safetensors + model_config.yaml, module docstring), or one of those files;
    None = the shipped prior. Raises `InputFileError` for anything else."""
    if path is None:
        folder = SHIPPED_PRIOR_DIR
        if not (folder / PRIOR_JSON).is_file():
            raise InputFileError("no shipped prior is installed", path=folder / PRIOR_JSON,
                                 hint="train one with `roshi prior train` or pass --prior PATH")
    else:
        folder = Path(path)
        if folder.is_file():
            folder = folder.parent
        if not folder.is_dir():
            raise InputFileError("does not exist", path=path, field="--prior")
    if (folder / PRIOR_JSON).is_file():
        return _load_roshi(folder, device)
    found = _find_egoallo(folder)
    if found is not None:
        weights, cfg_path = found
        cfg = read_egoallo_config(cfg_path)
        state, _ = _read_safetensors(weights)
        model = _build(cfg, _strip_prefix(state), weights, device)
        return Prior(config=cfg, model=model, path=str(folder), sha256=file_sha256(weights),
                     card=dict(_EGOALLO_CARD), skeleton_kind="smplh", kind="egoallo")
    raise InputFileError("is neither a roshi prior (prior.json + prior.safetensors) nor an EgoAllo "
                         "checkpoint (model.safetensors + model_config.yaml)", path=folder,
                         field="--prior")


def _load_roshi(folder: Path, device: str) -> Prior:
    meta_path = folder / PRIOR_JSON
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise InputFileError(f"cannot read: {err}", path=meta_path) from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise InputFileError(f"is not a {FORMAT} file", path=meta_path, field="format")
    if int(meta.get("format_version", 0)) > FORMAT_VERSION:
        raise InputFileError(f"format_version {meta.get('format_version')} is newer than this "
                             f"roshi reads ({FORMAT_VERSION})", path=meta_path,
                             field="format_version", hint="update roshi")
    try:
        cfg = DenoiserConfig.from_dict(meta["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise InputFileError(f"bad denoiser config: {err}", path=meta_path, field="config") from None
    weights = folder / meta.get("weights", PRIOR_WEIGHTS)
    if not weights.is_file():
        raise InputFileError("weights file is missing", path=weights)
    state, _ = _read_safetensors(weights)
    model = _build(cfg, state, weights, device)
    card = dict(meta.get("card") or {})
    return Prior(config=cfg, model=model, path=str(folder), sha256=file_sha256(weights), card=card,
                 skeleton_kind=str(meta.get("skeleton_kind", card.get("skeleton_kind", "default"))),
                 kind="roshi")


# --------------------------------------------------------------------------------------------
# Saving
# --------------------------------------------------------------------------------------------


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def save_prior(model: Denoiser, cfg: DenoiserConfig, out_dir: str | Path, card: dict) -> Path:
    """Write `out_dir`/prior.safetensors + prior.json (atomically, each file) and return `out_dir`.
    `card` is stored as the model card (JSON-safe dict); its "skeleton_kind" (default "default")
    is also stored at the top level."""
    from safetensors.torch import save as st_save

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to("cpu", torch.float32).contiguous() for k, v in model.state_dict().items()}
    blob = st_save(state, metadata={"format": FORMAT, "config": json.dumps(cfg.to_dict())})
    _atomic_write_bytes(out / PRIOR_WEIGHTS, blob)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "weights": PRIOR_WEIGHTS,
            "config": cfg.to_dict(), "skeleton_kind": card.get("skeleton_kind", "default"),
            "num_parameters": count_parameters(model),
            "sha256": hashlib.sha256(blob).hexdigest(), "card": card}
    _atomic_write_bytes(out / PRIOR_JSON, (json.dumps(meta, indent=1) + "\n").encode())
    return out


def prior_info(path: str | Path | None = None) -> dict:
    """Summary of a prior for `roshi prior info`: kind, path, sha256, config, parameters, card."""
    p = load_prior(path)
    return {"kind": p.kind, "path": p.path, "sha256": p.sha256, "config": p.config.to_dict(),
            "num_parameters": count_parameters(p.model), "skeleton_kind": p.skeleton_kind,
            "card": p.card}
