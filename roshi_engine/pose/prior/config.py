"""Configuration of the motion-prior denoiser (the EgoAllo architecture family).

`egoallo_config()` reproduces the published EgoAllo denoiser (brentyi/egoallo,
`network.EgoDenoiserConfig` defaults: d=512, ffn 2048, 4 heads, 6+6 layers, hands included, RoPE,
noise token, ~50 M parameters), so its checkpoints load with strict key matching.
`small_config()` is roshi's own CPU-trainable prior of the same family (~3 M parameters, no hands).

A config is saved beside the weights (prior.json, `to_dict`); `from_dict` ignores unknown keys so
that older or foreign configs (EgoAllo's model_config.yaml) still load.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal

__all__ = [
    "COND_DIM",
    "NUM_NOISE_LEVELS",
    "DenoiserConfig",
    "egoallo_config",
    "small_config",
    "config_by_name",
    "CONFIG_NAMES",
]

COND_DIM: int = 22
"""Raw per-frame conditioning width: 12 (relative CPF motion, 3x4) + 1 (CPF height above the
floor) + 9 (R_world_cpf with the heading removed)."""

NUM_NOISE_LEVELS: int = 1000
"""Diffusion steps T; noise levels t are integers in [0, T)."""


@dataclass(frozen=True)
class DenoiserConfig:
    """Hyper-parameters of `denoiser.Denoiser` (field defaults = EgoAllo's)."""

    d_latent: int = 512
    """Token width of the transformer."""
    d_feedforward: int = 2048
    """Hidden width of each transformer block's MLP."""
    num_heads: int = 4
    """Attention heads (d_latent must divide by it; RoPE acts on each head's d_latent/num_heads)."""
    encoder_layers: int = 6
    """Self-attention blocks over the conditioning tokens."""
    decoder_layers: int = 6
    """Self- + cross-attention blocks over the noisy-motion tokens."""
    include_hands: bool = True
    """Whether x carries 30 hand-joint rotation matrices (EgoAllo: yes; roshi's small prior: no)."""
    dropout: float = 0.0
    """Dropout probability in attention and MLPs (training only)."""
    fourier_freqs: int = 3
    """Fourier features of the conditioning: [x, sin(2^k x), cos(2^k x)], k = 0..fourier_freqs-1."""
    rope_theta: float = 1e4
    """Base of the rotary position embedding (interleaved pairs, as rotary_embedding_torch)."""
    d_noise_emb: int = 1024
    """Width of the learned noise-level embedding (Embedding(max_t, d_noise_emb))."""
    max_t: int = NUM_NOISE_LEVELS
    """Number of noise levels embedded."""
    activation: Literal["gelu", "relu"] = "gelu"
    """Non-linearity of the modality MLPs and transformer MLPs."""
    mask_self_attention: bool = True
    """Apply the key mask in self-attention. The published EgoAllo block computes its masked
    self-attention and then overwrites it with an unmasked one (the mask only reaches the
    cross-attention); `egoallo_config()` sets False to reproduce that. Identical without a mask."""
    name: str = "egoallo"
    """A label saved with the weights ("egoallo", "small", ...)."""

    def __post_init__(self) -> None:
        if self.d_latent % self.num_heads:
            raise ValueError(f"d_latent {self.d_latent} does not divide by num_heads {self.num_heads}")
        if (self.d_latent // self.num_heads) % 2:
            raise ValueError("the per-head width must be even for the rotary embedding")
        if self.activation not in ("gelu", "relu"):
            raise ValueError(f"activation must be 'gelu' or 'relu', got {self.activation!r}")

    @property
    def d_cond(self) -> int:
        """Width of the Fourier-encoded conditioning: 22 * (1 + 2 * fourier_freqs) (154)."""
        return COND_DIM * (1 + 2 * self.fourier_freqs)

    @property
    def head_dim(self) -> int:
        """Per-head width d_latent / num_heads."""
        return self.d_latent // self.num_heads

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict of every field."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DenoiserConfig:
        """Inverse of `to_dict`; unknown keys are ignored, missing ones take the defaults.
        Accepts EgoAllo's field names too (dropout_p)."""
        d = dict(d)
        if "dropout_p" in d and "dropout" not in d:
            d["dropout"] = d.pop("dropout_p")
        known = {f.name: f for f in fields(cls)}
        kwargs: dict[str, Any] = {}
        for k, v in d.items():
            if k not in known:
                continue
            t = known[k].type
            if t in ("int",) and v is not None:
                v = int(v)
            elif t in ("float",) and v is not None:
                v = float(v)
            elif t in ("bool",):
                v = bool(v)
            kwargs[k] = v
        return cls(**kwargs)

    def with_(self, **changes: Any) -> DenoiserConfig:
        """A copy with some fields changed."""
        return replace(self, **changes)


def egoallo_config() -> DenoiserConfig:
    """The published EgoAllo denoiser (REFERENCE.md "EgoAllo"; ~50 M parameters, hands included)."""
    return DenoiserConfig(mask_self_attention=False, name="egoallo")


def small_config() -> DenoiserConfig:
    """roshi's own prior: same family, d=128, ffn 512, 4 heads, 4+4 layers, noise embedding 256,
    no hands (2.41 M parameters; trains on a 2-core CPU in about an hour)."""
    return DenoiserConfig(d_latent=128, d_feedforward=512, num_heads=4, encoder_layers=4,
                          decoder_layers=4, include_hands=False, dropout=0.0, d_noise_emb=256,
                          mask_self_attention=True, name="small")


CONFIG_NAMES: tuple[str, ...] = ("small", "egoallo")
"""Names `config_by_name` accepts (`roshi prior train --config`)."""


def config_by_name(name: str) -> DenoiserConfig:
    """`small_config()` or `egoallo_config()` by name."""
    if name == "small":
        return small_config()
    if name == "egoallo":
        return egoallo_config()
    raise ValueError(f"unknown prior config {name!r}; expected one of {', '.join(CONFIG_NAMES)}")
