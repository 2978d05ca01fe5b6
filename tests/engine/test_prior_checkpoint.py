"""Prior checkpoints: roshi format round trip, EgoAllo checkpoint folders (safe YAML, strict keys)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from safetensors.torch import save_file

from roshi_engine.errors import InputFileError
from roshi_engine.pose.prior.checkpoint import (file_sha256, load_prior, prior_info,
                                                read_egoallo_config, save_prior)
from roshi_engine.pose.prior.config import DenoiserConfig
from roshi_engine.pose.prior.denoiser import Denoiser

torch.set_num_threads(1)


def tiny(**kw) -> DenoiserConfig:
    base = dict(d_latent=32, d_feedforward=64, num_heads=4, encoder_layers=1, decoder_layers=1,
                include_hands=False, d_noise_emb=16, name="tiny")
    base.update(kw)
    return DenoiserConfig(**base)


def _outputs(model: Denoiser) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 6, model.x_dim, generator=g)
    c = torch.randn(2, 6, 22, generator=g)
    with torch.no_grad():
        return model.eval()(x, torch.tensor([5, 900]), c)


def test_roshi_round_trip(tmp_path: Path) -> None:
    cfg = tiny()
    model = Denoiser(cfg)
    out = save_prior(model, cfg, tmp_path / "p", {"name": "test prior", "skeleton_kind": "default"})
    assert (out / "prior.safetensors").is_file() and (out / "prior.json").is_file()
    meta = json.loads((out / "prior.json").read_text())
    assert meta["format"] == "roshi-prior" and meta["sha256"] == file_sha256(out / "prior.safetensors")
    for where in (out, out / "prior.json", out / "prior.safetensors"):
        p = load_prior(where)
        assert p.config == cfg and p.kind == "roshi" and p.skeleton_kind == "default"
        assert p.card["name"] == "test prior" and not p.model.training
        torch.testing.assert_close(_outputs(p.model), _outputs(model))
    info = prior_info(out)
    assert info["num_parameters"] == sum(v.numel() for v in model.state_dict().values())


def test_roshi_strict_keys_and_bad_files(tmp_path: Path) -> None:
    cfg = tiny()
    out = save_prior(Denoiser(cfg), cfg, tmp_path / "p", {})
    meta = json.loads((out / "prior.json").read_text())
    # config that does not fit the weights -> one-line InputFileError
    meta["config"]["decoder_layers"] = 2
    (out / "prior.json").write_text(json.dumps(meta))
    with pytest.raises(InputFileError, match="missing"):
        load_prior(out)
    meta["config"]["decoder_layers"] = 1
    meta["config"]["d_feedforward"] = 128
    (out / "prior.json").write_text(json.dumps(meta))
    with pytest.raises(InputFileError, match="shape"):
        load_prior(out)
    (out / "prior.json").write_text("{not json")
    with pytest.raises(InputFileError):
        load_prior(out)
    with pytest.raises(InputFileError):
        load_prior(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="neither"):
        load_prior(tmp_path / "empty")


EGOALLO_YAML = """!!python/object:egoallo.network.EgoDenoiserConfig
activation: gelu
cond_param: ours
d_feedforward: 64
d_latent: 32
d_noise_emb: 16
decoder_layers: 1
dropout_p: 0.0
encoder_layers: 1
fourier_enc_freqs: 3
include_canonicalized_cpf_rotation_in_cond: true
include_hand_positions_cond: false
include_hands: true
max_t: 1000
noise_conditioning: token
num_heads: 4
positional_encoding: rope
xattn_mode: kv_from_cond_q_from_x
"""


def _egoallo_folder(root: Path, yaml_text: str = EGOALLO_YAML, prefix: str = "") -> Path:
    """The release layout: <root>/model_config.yaml + <root>/checkpoints_N/model.safetensors."""
    cfg = read_egoallo_config_text(root, yaml_text)
    model = Denoiser(cfg)
    ck = root / "checkpoints_3000"
    ck.mkdir(parents=True)
    save_file({prefix + k: v.contiguous() for k, v in model.state_dict().items()},
              str(ck / "model.safetensors"))
    return ck


def read_egoallo_config_text(root: Path, text: str) -> DenoiserConfig:
    root.mkdir(parents=True, exist_ok=True)
    (root / "model_config.yaml").write_text(text)
    return read_egoallo_config(root / "model_config.yaml")


def test_egoallo_checkpoint_folder(tmp_path: Path) -> None:
    ck = _egoallo_folder(tmp_path / "egoallo_checkpoint")
    cfg = read_egoallo_config(tmp_path / "egoallo_checkpoint" / "model_config.yaml")
    assert cfg.include_hands and not cfg.mask_self_attention and cfg.d_latent == 32
    for where in (ck, ck / "model.safetensors", tmp_path / "egoallo_checkpoint"):
        p = load_prior(where)
        assert p.kind == "egoallo" and p.skeleton_kind == "smplh" and p.config == cfg
        assert p.model.x_dim == 496
        assert p.sha256 == file_sha256(ck / "model.safetensors")


def test_egoallo_prefixed_keys_are_stripped(tmp_path: Path) -> None:
    ck = _egoallo_folder(tmp_path / "e", prefix="module.")
    assert load_prior(ck).kind == "egoallo"


def test_egoallo_strict_keys(tmp_path: Path) -> None:
    ck = _egoallo_folder(tmp_path / "e")
    # same weights but the yaml claims one more decoder layer -> missing keys
    (tmp_path / "e" / "model_config.yaml").write_text(
        EGOALLO_YAML.replace("decoder_layers: 1", "decoder_layers: 2"))
    with pytest.raises(InputFileError, match="missing"):
        load_prior(ck)
    # hands off in the config but hand weights present -> unexpected keys
    (tmp_path / "e" / "model_config.yaml").write_text(
        EGOALLO_YAML.replace("include_hands: true", "include_hands: false"))
    with pytest.raises(InputFileError, match="unexpected"):
        load_prior(ck)


def test_egoallo_yaml_is_parsed_safely(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    evil = EGOALLO_YAML + f"extra: !!python/object/apply:os.system ['touch {marker}']\n"
    (tmp_path / "model_config.yaml").write_text(evil)
    cfg = read_egoallo_config(tmp_path / "model_config.yaml")
    assert cfg.d_latent == 32 and not marker.exists()


def test_egoallo_unsupported_options(tmp_path: Path) -> None:
    (tmp_path / "model_config.yaml").write_text(
        EGOALLO_YAML.replace("noise_conditioning: token", "noise_conditioning: film"))
    with pytest.raises(InputFileError, match="noise_conditioning"):
        read_egoallo_config(tmp_path / "model_config.yaml")


def test_no_shipped_prior_is_a_user_error(monkeypatch, tmp_path: Path) -> None:
    import roshi_engine.pose.prior.checkpoint as ck
    monkeypatch.setattr(ck, "SHIPPED_PRIOR_DIR", tmp_path)
    with pytest.raises(InputFileError, match="shipped"):
        ck.load_prior(None)
