"""The motion-prior denoiser: EgoAllo's transformer (brentyi/egoallo `network.EgoDenoiser`).

Inputs: the noisy state x_t (B, T, x_dim) (`layout`), the noise level t (B,) int64 in [0, 1000)
(index of the cosine schedule's alpha_bar, `schedule.cosine_alpha_bar`; EgoAllo counts 1..1000 and
embeds t-1, which is the same embedding row), the head conditioning (B, T, 22)
(`conditioning.cpf_conditioning`) and an optional mask (B, T) bool (True = a real frame).
Output: the predicted clean state x0 (B, T, x_dim), rotation blocks NOT projected to SO(3)
(`layout.unpack_x` projects).

Architecture (module and parameter names are EgoAllo's, so its state dict loads strictly):
- `encoders[m]`: per-modality MLP Linear-act-Linear-act-Linear (m = betas, body_rotmats, contacts,
  [hand_rotmats]); their outputs are summed into one token per frame.
- `latent_from_cond`: Linear(d_cond=154, d) on the Fourier-encoded conditioning.
- `noise_emb`: Embedding(1000, d_noise) -> `noise_emb_token_proj` Linear(d_noise, d, no bias): a
  token prepended to both the encoder and the decoder sequences (T+1 tokens).
- `encoder_layers[i]`: post-LN self-attention blocks over the conditioning tokens.
- `decoder_layers[i]`: post-LN self-attention + cross-attention (queries from the motion tokens,
  keys/values from the encoder output) blocks.
- Attention projections have no bias; each block has its own rotary embedding
  (`rotary_emb.freqs`, (head_dim/2,), theta 1e4, interleaved pairs) applied to queries and keys
  by token position (the noise token is position 0).
- `decoders[m]`: per-modality MLP Linear-LayerNorm-act-Linear-act-Linear back to each modality.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from roshi_engine.pose.prior.conditioning import fourier_encode
from roshi_engine.pose.prior.config import COND_DIM, DenoiserConfig
from roshi_engine.pose.prior.layout import modality_dims, x_dim

__all__ = ["Denoiser", "RotaryEmbedding", "TransformerBlock", "count_parameters"]


def _activation(name: str) -> nn.Module:
    return nn.GELU() if name == "gelu" else nn.ReLU()


class RotaryEmbedding(nn.Module):
    """Rotary position embedding with interleaved pairs (rotary_embedding_torch's "lang" mode):
    channel pairs (2i, 2i+1) rotate by angle pos * freqs[i], freqs[i] = theta^(-2i/dim).
    `freqs` is a (non-learned) parameter, as in the library, so it appears in the state dict."""

    def __init__(self, dim: int, theta: float = 1e4) -> None:
        super().__init__()
        freqs = 1.0 / (theta ** (torch.arange(0, dim, 2)[: dim // 2].float() / dim))
        self.freqs = nn.Parameter(freqs, requires_grad=False)

    def cos_sin(self, n: int, dtype: torch.dtype, device: torch.device
                ) -> tuple[torch.Tensor, torch.Tensor]:
        """(n, dim) cos and sin tables for positions 0..n-1."""
        pos = torch.arange(n, device=device, dtype=self.freqs.dtype)
        ang = torch.repeat_interleave(pos[:, None] * self.freqs[None, :], 2, dim=-1)
        return ang.cos().to(dtype), ang.sin().to(dtype)

    @staticmethod
    def rotate(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
        """Rotate (..., n, dim) by the tables (n, dim)."""
        x1, x2 = x.unflatten(-1, (-1, 2)).unbind(-1)
        rot = torch.stack((-x2, x1), dim=-1).flatten(-2)
        return x * cos + rot * sin


class TransformerBlock(nn.Module):
    """Post-LN block: self-attention, optional cross-attention, MLP (EgoAllo's TransformerBlock,
    token noise conditioning, RoPE)."""

    def __init__(self, cfg: DenoiserConfig, *, cross_attention: bool) -> None:
        super().__init__()
        d = cfg.d_latent
        self.num_heads = cfg.num_heads
        self.dropout_p = cfg.dropout
        self.mask_self_attention = cfg.mask_self_attention
        self.sattn_qkv_proj = nn.Linear(d, 3 * d, bias=False)
        self.sattn_out_proj = nn.Linear(d, d, bias=False)
        self.layernorm1 = nn.LayerNorm(d)
        self.layernorm2 = nn.LayerNorm(d)
        self.rotary_emb = RotaryEmbedding(cfg.head_dim, cfg.rope_theta)
        self.cross_attention = cross_attention
        if cross_attention:
            self.xattn_kv_proj = nn.Linear(d, 2 * d, bias=False)
            self.xattn_q_proj = nn.Linear(d, d, bias=False)
            self.xattn_layernorm = nn.LayerNorm(d)
            self.xattn_out_proj = nn.Linear(d, d, bias=False)
        self.activation = _activation(cfg.activation)
        self.dropout = nn.Dropout(cfg.dropout)
        self.mlp0 = nn.Linear(d, cfg.d_feedforward)
        self.mlp1 = nn.Linear(cfg.d_feedforward, d)

    def _heads(self, x: torch.Tensor) -> torch.Tensor:
        b, n, _ = x.shape
        return x.reshape(b, n, self.num_heads, -1).transpose(1, 2)   # (b, h, n, dh)

    def _merge(self, x: torch.Tensor) -> torch.Tensor:
        b, h, n, dh = x.shape
        return x.transpose(1, 2).reshape(b, n, h * dh)

    def _attend(self, q, k, v, attn_mask):
        p = self.dropout_p if self.training else 0.0
        return F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask, dropout_p=p)

    def forward(self, x: torch.Tensor, attn_mask: torch.Tensor | None,
                cond: torch.Tensor | None = None) -> torch.Tensor:
        """x (B, N, d); attn_mask (B, 1, N, N) bool (True = attend) or None; cond (B, N, d)."""
        n = x.shape[1]
        cos, sin = self.rotary_emb.cos_sin(n, x.dtype, x.device)
        # EgoAllo's "b t (qkv nh dh) -> qkv b nh t dh"
        qkv = self.sattn_qkv_proj(x).reshape(x.shape[0], n, 3, self.num_heads, -1)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)
        q = self.rotary_emb.rotate(q, cos, sin)
        k = self.rotary_emb.rotate(k, cos, sin)
        a = self._attend(q, k, v, attn_mask if self.mask_self_attention else None)
        x = self.layernorm1(x + self.sattn_out_proj(self.dropout(self._merge(a))))
        if self.cross_attention:
            assert cond is not None
            kv = self.xattn_kv_proj(cond).reshape(cond.shape[0], cond.shape[1], 2, self.num_heads, -1)
            k, v = kv.permute(2, 0, 3, 1, 4)
            q = self._heads(self.xattn_q_proj(x))
            q = self.rotary_emb.rotate(q, cos, sin)
            k = self.rotary_emb.rotate(k, cos, sin)
            a = self._attend(q, k, v, attn_mask)
            x = self.xattn_layernorm(x + self.xattn_out_proj(self._merge(a)))
        h = self.mlp1(self.dropout(self.activation(self.mlp0(x))))
        return self.layernorm2(x + h)


class Denoiser(nn.Module):
    """x0-predicting denoiser (module docstring). `cfg` is kept as `self.cfg`."""

    def __init__(self, cfg: DenoiserConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_latent
        dims = modality_dims(cfg)
        self.encoders = nn.ModuleDict({
            k: nn.Sequential(nn.Linear(m, d), _activation(cfg.activation), nn.Linear(d, d),
                             _activation(cfg.activation), nn.Linear(d, d))
            for k, m in dims.items()})
        self.decoders = nn.ModuleDict({
            k: nn.Sequential(nn.Linear(d, d), nn.LayerNorm(d), _activation(cfg.activation),
                             nn.Linear(d, d), _activation(cfg.activation), nn.Linear(d, m))
            for k, m in dims.items()})
        self.latent_from_cond = nn.Linear(cfg.d_cond, d)
        self.noise_emb = nn.Embedding(cfg.max_t, cfg.d_noise_emb)
        self.noise_emb_token_proj = nn.Linear(cfg.d_noise_emb, d, bias=False)
        self.encoder_layers = nn.ModuleList(
            [TransformerBlock(cfg, cross_attention=False) for _ in range(cfg.encoder_layers)])
        self.decoder_layers = nn.ModuleList(
            [TransformerBlock(cfg, cross_attention=True) for _ in range(cfg.decoder_layers)])

    @property
    def x_dim(self) -> int:
        """Width of the state vector (226 without hands, 496 with)."""
        return x_dim(self.cfg)

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, cond: torch.Tensor,
                mask: torch.Tensor | None = None) -> torch.Tensor:
        """x0 (B, T, x_dim) from x_t (B, T, x_dim), t (B,) int64 in [0, max_t), cond (B, T, 22),
        mask (B, T) bool or None."""
        B, T, D = x_t.shape
        if D != self.x_dim:
            raise ValueError(f"x_t has width {D}, expected {self.x_dim}")
        if cond.shape != (B, T, COND_DIM):
            raise ValueError(f"cond must be {(B, T, COND_DIM)}, got {tuple(cond.shape)}")
        t = t.reshape(-1).expand(B) if t.numel() == 1 else t
        if t.shape != (B,):
            raise ValueError(f"t must be ({B},), got {tuple(t.shape)}")
        dims = modality_dims(self.cfg)
        parts = torch.split(x_t, list(dims.values()), dim=-1)
        x_enc = sum(self.encoders[k](p) for k, p in zip(dims, parts))
        token = self.noise_emb_token_proj(self.noise_emb(t.long()))[:, None, :]   # (B, 1, d)
        enc = torch.cat([token, self.latent_from_cond(fourier_encode(cond, self.cfg.fourier_freqs))], 1)
        dec = torch.cat([token, x_enc], dim=1)
        attn_mask = None
        if mask is not None:
            if mask.shape != (B, T):
                raise ValueError(f"mask must be {(B, T)}, got {tuple(mask.shape)}")
            keys = torch.cat([mask.new_ones((B, 1)), mask.bool()], dim=1)
            attn_mask = keys[:, None, None, :].expand(B, 1, T + 1, T + 1)
        for layer in self.encoder_layers:
            enc = layer(enc, attn_mask)
        for layer in self.decoder_layers:
            dec = layer(dec, attn_mask, cond=enc)
        dec = dec[:, 1:, :]
        return torch.cat([self.decoders[k](dec) for k in dims], dim=-1)


def count_parameters(model: nn.Module) -> int:
    """Number of parameters (the fixed rotary `freqs` included, as in the state dict)."""
    return sum(p.numel() for p in model.parameters())
