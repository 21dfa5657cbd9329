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


def apply(layer: nn.Module, x: torch.Tensor, per_sample: bool) -> torch.Tensor:
    """``layer(x)``; with ``per_sample`` every sample's result is independent of the batch.

    CPU GEMM kernels pick their blocking from the whole problem, so one sample's outputs
    change in the last bits with the batch size (measured: the chunk head). Per sample, a
    Linear becomes one GEMM per sample (``bmm`` over the batch with the weight broadcast),
    whose shape — hence its arithmetic — does not depend on how many samples share the call;
    the other layers of the token stage are elementwise or reduce within one sample (norms,
    softmax). (The image encoder runs per sample instead: :meth:`ReferenceVLA.forward`.)
    """
    if isinstance(layer, nn.Sequential):
        for sub in layer:
            x = apply(sub, x, per_sample)
        return x
    if not per_sample:
        return layer(x)
    if isinstance(layer, nn.Linear):
        b = x.reshape(-1, x.shape[-2] if x.dim() > 2 else 1, x.shape[-1])
        w = layer.weight.t().expand(b.shape[0], *layer.weight.t().shape)
        return (torch.bmm(b, w) + layer.bias).reshape(*x.shape[:-1], -1)
    return layer(x)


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

    def forward(self, x: torch.Tensor, log_m: torch.Tensor,
                per_sample: bool = False) -> torch.Tensor:
        b, s, d = x.shape
        q, k, v = apply(self.qkv, x, per_sample).view(b, s, 3, self.h, d // self.h).permute(2, 0, 3, 1, 4)
        scores = q @ k.transpose(-1, -2) * (d // self.h) ** -0.5
        # eq. 11: softmax(QKᵀ/√d + log M) V — masked keys get exactly zero weight.
        attn = torch.softmax(scores + log_m[:, None, None, :], dim=-1)
        return apply(self.out, (attn @ v).transpose(1, 2).reshape(b, s, d), per_sample)


class Block(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(cfg.d_model), nn.LayerNorm(cfg.d_model)
        self.attn = MaskedSelfAttention(cfg.d_model, cfg.n_heads)
        self.mlp = nn.Sequential(nn.Linear(cfg.d_model, cfg.ffn), nn.GELU(),
                                 nn.Linear(cfg.ffn, cfg.d_model))

    def forward(self, x, log_m, per_sample: bool = False):
        x = x + self.attn(self.ln1(x), log_m, per_sample)
        return x + apply(self.mlp, self.ln2(x), per_sample)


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
                words: torch.Tensor, per_sample: bool = False) -> torch.Tensor:
        """Predict normalised action chunks.

        Args:
            images: (B, C, 3, S, S) float in [0, 1]; a missing camera's slot holds zeros.
            avail: (B, C) float 0/1 availability flags m^r per camera.
            proprio: (B, proprio_dim) normalised proprioception.
            words: (B, W) int64 hashed instruction words, −1 = padding.
            per_sample: make each sample's output independent of the batch it is in (see
                :func:`apply`), as the policy's batched queries need.

        Returns:
            (B, horizon, action_dim).
        """
        cfg = self.cfg
        b, c = avail.shape
        g2 = cfg.grid ** 2
        if per_sample:  # each sample's cameras in one call, the very call a lone query makes
            vis = torch.cat([self.encoder(images[i]) for i in range(b)]).view(b, c, g2, -1)
        else:
            vis = self.encoder(images.flatten(0, 1)).view(b, c, g2, -1)
        vis = (vis + self.pos_embed[None] + self.camera_embed[None]).flatten(1, 2)
        # Mean over real words only (padding −1 weighs 0); an empty instruction gives zeros.
        w = (words >= 0).to(self.words.weight.dtype)
        inst = (self.words(words.clamp(min=0)) * w[..., None]).sum(1) / w.sum(1, keepdim=True).clamp(min=1.0)
        fixed = torch.stack([self.readout.expand(b, 1, -1)[:, 0],
                             apply(self.proprio, proprio, per_sample), inst,
                             apply(self.avail, avail, per_sample)], dim=1) + self.type_embed[None]
        x = torch.cat([fixed, vis], dim=1)
        keep = torch.cat([torch.ones(b, N_FIXED, dtype=avail.dtype, device=avail.device),
                          avail.repeat_interleave(g2, dim=1)], dim=1)
        log_m = torch.log(keep)  # eq. 11: log 1 = 0, log 0 = −∞
        for blk in self.blocks:
            x = blk(x, log_m, per_sample)
        x = self.ln(x)
        out = apply(self.head, torch.cat([x[:, 0], x[:, 1]], dim=-1), per_sample)  # readout + proprio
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
