"""The reference VLA network (torch): visual tokens per camera, masked attention (eq. 11).

Token sequence per sample::

    [readout, proprio, instruction, availability, cam_0 grid² tokens, …, cam_{C-1} grid² tokens]

Only visual tokens can be masked. Every normalisation is per token (LayerNorm) or per image
(GroupNorm inside one camera's encoder); there is no batch norm and no pooling across tokens,
so a masked camera's pixels can reach nothing but its own (never attended) tokens.
"""

from __future__ import annotations

import hashlib

import torch
from torch import nn

from .config import ModelConfig

N_FIXED = 4  # readout, proprio, instruction, availability: never masked, so no row is all −∞


class ImageEncoder(nn.Module):
    """A small CNN: image_size² RGB → grid² tokens of d_model (shared by all cameras)."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d = cfg.d_model

        def block(cin, cout, k, s):
            return [nn.Conv2d(cin, cout, k, s, k // 2), nn.GroupNorm(8, cout), nn.GELU()]

        self.net = nn.Sequential(*block(3, 32, 5, 2), *block(32, 64, 3, 2), *block(64, 64, 3, 2),
                                 *block(64, d, 3, 1))
        self.pool = nn.AdaptiveAvgPool2d(cfg.grid)  # within one image: spatial, not across tokens

    def forward(self, x: torch.Tensor) -> torch.Tensor:  # (N, 3, H, W) float in [0, 1]
        f = self.pool(self.net(x))  # (N, d, g, g)
        return f.flatten(2).transpose(1, 2)  # (N, g², d)


class MaskedSelfAttention(nn.Module):
    """Multi-head self-attention with the additive mask log M of eq. 11 (log 0 = −∞)."""

    def __init__(self, d: int, heads: int):
        super().__init__()
        self.h = heads
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)

    def forward(self, x: torch.Tensor, log_m: torch.Tensor) -> torch.Tensor:
        b, s, d = x.shape
        q, k, v = self.qkv(x).view(b, s, 3, self.h, d // self.h).permute(2, 0, 3, 1, 4)
        scores = q @ k.transpose(-1, -2) * (d // self.h) ** -0.5
        # eq. 11: softmax(QKᵀ/√d + log M) V — masked keys get exactly zero weight.
        attn = torch.softmax(scores + log_m[:, None, None, :], dim=-1)
        return self.out((attn @ v).transpose(1, 2).reshape(b, s, d))


class Block(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(cfg.d_model), nn.LayerNorm(cfg.d_model)
        self.attn = MaskedSelfAttention(cfg.d_model, cfg.n_heads)
        self.mlp = nn.Sequential(nn.Linear(cfg.d_model, cfg.ffn), nn.GELU(),
                                 nn.Linear(cfg.ffn, cfg.d_model))

    def forward(self, x, log_m):
        x = x + self.attn(self.ln1(x), log_m)
        return x + self.mlp(self.ln2(x))


class ReferenceVLA(nn.Module):
    """π_θ(a | {(Ĩ^r, m^r)}, s, g) of eq. 4 with a deterministic chunk head.

    Args:
        cfg: the architecture.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        d, c, g2 = cfg.d_model, len(cfg.cameras), cfg.grid ** 2
        self.encoder = ImageEncoder(cfg)
        self.camera_embed = nn.Parameter(torch.zeros(c, 1, d))
        self.pos_embed = nn.Parameter(torch.zeros(1, g2, d))
        self.readout = nn.Parameter(torch.zeros(1, 1, d))
        self.proprio = nn.Sequential(nn.Linear(cfg.proprio_dim, d), nn.GELU(), nn.Linear(d, d))
        self.words = nn.Embedding(cfg.vocab, d)
        self.avail = nn.Linear(c, d)  # the flags m^r themselves, as a never-masked token
        self.type_embed = nn.Parameter(torch.zeros(N_FIXED, d))
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.n_layers))
        self.ln = nn.LayerNorm(d)
        self.head = nn.Sequential(nn.Linear(2 * d, cfg.head_hidden), nn.GELU(),
                                  nn.Linear(cfg.head_hidden, cfg.horizon * cfg.action_dim))
        for p in (self.camera_embed, self.pos_embed, self.readout, self.type_embed):
            nn.init.normal_(p, std=0.02)

    def forward(self, images: torch.Tensor, avail: torch.Tensor, proprio: torch.Tensor,
                words: torch.Tensor) -> torch.Tensor:
        """Predict normalised action chunks.

        Args:
            images: (B, C, 3, S, S) float in [0, 1]; a missing camera's slot holds zeros.
            avail: (B, C) float 0/1 availability flags m^r per camera.
            proprio: (B, proprio_dim) normalised proprioception.
            words: (B, W) int64 hashed instruction words, −1 = padding.

        Returns:
            (B, horizon, action_dim).
        """
        cfg = self.cfg
        b, c = avail.shape
        g2 = cfg.grid ** 2
        vis = self.encoder(images.flatten(0, 1)).view(b, c, g2, -1)
        vis = (vis + self.pos_embed[None] + self.camera_embed[None]).flatten(1, 2)
        # Mean over real words only (padding −1 weighs 0); an empty instruction gives zeros.
        w = (words >= 0).to(self.words.weight.dtype)
        inst = (self.words(words.clamp(min=0)) * w[..., None]).sum(1) / w.sum(1, keepdim=True).clamp(min=1.0)
        fixed = torch.stack([self.readout.expand(b, 1, -1)[:, 0], self.proprio(proprio), inst,
                             self.avail(avail)], dim=1) + self.type_embed[None]
        x = torch.cat([fixed, vis], dim=1)
        keep = torch.cat([torch.ones(b, N_FIXED, dtype=avail.dtype, device=avail.device),
                          avail.repeat_interleave(g2, dim=1)], dim=1)
        log_m = torch.log(keep)  # eq. 11: log 1 = 0, log 0 = −∞
        for blk in self.blocks:
            x = blk(x, log_m)
        x = self.ln(x)
        out = self.head(torch.cat([x[:, 0], x[:, 1]], dim=-1))  # readout + proprio tokens
        return out.view(b, cfg.horizon, cfg.action_dim)


def n_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def weights_digest(model: nn.Module) -> str:
    """sha256 over the state dict's tensors (stable across torch.save's container format)."""
    h = hashlib.sha256()
    for k, v in sorted(model.state_dict().items()):
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()
