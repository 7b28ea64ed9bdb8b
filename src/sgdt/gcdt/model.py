"""The goal-conditioned decision transformer (GCDT), in one file in the spirit of nanoGPT.

Tokens per timestep: return-to-go R̂, state s, subgoal g, action a; a GPT-style causal
transformer reads (R̂_k, s_k, g_k, a_k, ..., R̂_t, s_t, g_t) and the output at g_t's token
is decoded to a_t. With ``use_goals=False`` the g tokens are dropped (the paper's
"without subgoals" ablation) and a_t is decoded at s_t's token.

Actions are predicted as tool displacements, a_t - tools(s_t), scaled by ``action_scale``
(the constraint checker's maximum step): the same waypoint, in a well-conditioned unit.
The goal encoder sees g_t both absolutely and relative to the tools.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
from torch.nn import functional as F

from sgdt.sim.encoder import ACTION_DIM, GOAL_DIM, STATE_DIM


@dataclass
class GCDTConfig:
    context: int = 8
    """K, timesteps in the context window."""
    n_embd: int = 96
    """Width of every token embedding."""
    n_layer: int = 3
    """Transformer blocks."""
    n_head: int = 4
    """Attention heads."""
    dropout: float = 0.05
    """Dropout in attention and MLPs."""
    max_timestep: int = 512
    """Largest episode step the timestep embedding knows."""
    use_goals: bool = True
    """False: the paper's ablation without subgoal tokens."""
    action_scale: float = 0.25
    """Metres of tool displacement that map to 1.0 in the model's output."""
    rtg_scale: float = 8.0
    """Returns-to-go are divided by this before embedding."""

    def to_dict(self) -> dict:
        return asdict(self)


class CausalSelfAttention(nn.Module):
    def __init__(self, cfg: GCDTConfig):
        super().__init__()
        self.qkv = nn.Linear(cfg.n_embd, 3 * cfg.n_embd)
        self.proj = nn.Linear(cfg.n_embd, cfg.n_embd)
        self.n_head, self.dropout = cfg.n_head, cfg.dropout
        self.resid = nn.Dropout(cfg.dropout)

    def forward(self, x):
        B, T, C = x.shape
        q, k, v = self.qkv(x).split(C, dim=2)
        q = q.view(B, T, self.n_head, C // self.n_head).transpose(1, 2)  # (B, h, T, c)
        k = k.view(B, T, self.n_head, C // self.n_head).transpose(1, 2)
        v = v.view(B, T, self.n_head, C // self.n_head).transpose(1, 2)
        y = F.scaled_dot_product_attention(q, k, v, is_causal=True,
                                           dropout_p=self.dropout if self.training else 0.0)
        return self.resid(self.proj(y.transpose(1, 2).contiguous().view(B, T, C)))


class Block(nn.Module):
    def __init__(self, cfg: GCDTConfig):
        super().__init__()
        self.ln1, self.ln2 = nn.LayerNorm(cfg.n_embd), nn.LayerNorm(cfg.n_embd)
        self.attn = CausalSelfAttention(cfg)
        self.mlp = nn.Sequential(nn.Linear(cfg.n_embd, 4 * cfg.n_embd), nn.GELU(),
                                 nn.Linear(4 * cfg.n_embd, cfg.n_embd), nn.Dropout(cfg.dropout))

    def forward(self, x):
        x = x + self.attn(self.ln1(x))
        return x + self.mlp(self.ln2(x))


class GCDT(nn.Module):
    def __init__(self, cfg: GCDTConfig):
        super().__init__()
        self.cfg = cfg
        self.embed_rtg = nn.Linear(1, cfg.n_embd)
        self.embed_state = nn.Linear(STATE_DIM, cfg.n_embd)
        self.embed_goal = nn.Linear(2 * GOAL_DIM, cfg.n_embd)
        self.embed_action = nn.Linear(ACTION_DIM, cfg.n_embd)
        self.embed_time = nn.Embedding(cfg.max_timestep, cfg.n_embd)
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList([Block(cfg) for _ in range(cfg.n_layer)])
        self.ln_f = nn.LayerNorm(cfg.n_embd)
        self.head = nn.Sequential(nn.Linear(cfg.n_embd, cfg.n_embd), nn.GELU(),
                                  nn.Linear(cfg.n_embd, ACTION_DIM))
        self.apply(self._init)

    @staticmethod
    def _init(module):
        if isinstance(module, (nn.Linear, nn.Embedding)):
            nn.init.normal_(module.weight, 0.0, 0.02)
            if getattr(module, "bias", None) is not None:
                nn.init.zeros_(module.bias)

    def tokens_per_step(self) -> int:
        return 4 if self.cfg.use_goals else 3

    def forward(self, rtg, states, goals, actions, timesteps, targets=None, mask=None):
        """rtg (B,K,1), states (B,K,13), goals (B,K,6), actions (B,K,6) as displacements in
        model units, timesteps (B,K). Returns (predicted displacements (B,K,6), loss)."""
        B, K, _ = states.shape
        cfg = self.cfg
        t = self.embed_time(timesteps.clamp(max=cfg.max_timestep - 1))  # (B, K, C)
        tools = states[..., :6]
        parts = [self.embed_rtg(rtg / cfg.rtg_scale) + t, self.embed_state(states) + t]
        if cfg.use_goals:
            parts.append(self.embed_goal(torch.cat([goals, goals - tools], -1)) + t)
        parts.append(self.embed_action(actions) + t)
        n = len(parts)
        x = torch.stack(parts, dim=2).reshape(B, n * K, cfg.n_embd)  # (B, nK, C) interleaved
        x = self.drop(x)
        for block in self.blocks:
            x = block(x)
        x = self.ln_f(x).reshape(B, K, n, cfg.n_embd)
        pred = self.head(x[:, :, n - 2])  # the token just before a_t: g_t (or s_t)
        loss = None
        if targets is not None:
            err = ((pred - targets) ** 2).mean(-1)  # (B, K)
            loss = (err * mask).sum() / mask.sum().clamp(min=1) if mask is not None else err.mean()
        return pred, loss

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters())
