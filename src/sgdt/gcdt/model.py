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

import math
import os
from dataclasses import asdict, dataclass

import torch
import torch.nn as nn
from torch.nn import functional as F

from sgdt.sim.encoder import DEFAULT_OBS, OBSERVATIONS, goal_dim, obs_dim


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
    obs: str = DEFAULT_OBS
    """The state it reads: paper (tools, every object, flag: the default) or subgoal (tools,
    the subgoal's object and target, flag); the env must give it the same (CollabEnv(obs=...))."""
    arms: int = 2
    """Arms it acts for: the subgoal and action tokens hold 3 numbers per arm (taken from the
    training data)."""

    @property
    def state_dim(self) -> int:
        return obs_dim(self.obs, self.arms)

    @property
    def goal_dim(self) -> int:
        """Numbers in g_t, and in a_t: every arm's tool xyz."""
        return goal_dim(self.arms)

    def to_dict(self) -> dict:
        return asdict(self)

    def check(self, max_bytes: int | None = None) -> None:
        """Raise ValueError naming the first field out of range, or a model whose float32
        weights would not fit in ``max_bytes`` (default: half this machine's memory), before
        anything is allocated."""
        ints = {"context": (1, 4096), "n_embd": (1, 65536), "n_layer": (1, 1024),
                "n_head": (1, 4096), "max_timestep": (1, 1 << 20), "arms": (1, 16)}
        for name, (lo, hi) in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"{name} must be an integer in [{lo}, {hi}], not {value!r}")
        for name in ("dropout", "action_scale", "rtg_scale"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, not {value!r}")
        if not 0 <= self.dropout < 1 or self.action_scale <= 0 or self.rtg_scale <= 0:
            raise ValueError("dropout must be in [0, 1) and action_scale, rtg_scale positive")
        if not isinstance(self.use_goals, bool):
            raise ValueError(f"use_goals must be true or false, not {self.use_goals!r}")
        if self.obs not in OBSERVATIONS:
            raise ValueError(f"obs must be one of {', '.join(OBSERVATIONS)}, not {self.obs!r}")
        if self.n_embd % self.n_head:
            raise ValueError(f"n_embd ({self.n_embd}) must be a multiple of n_head "
                             f"({self.n_head})")
        need = 4 * self.param_estimate()
        if max_bytes is None:
            max_bytes = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") // 2
        if need > max_bytes:
            raise ValueError(f"these sizes make a model of {need / 2**30:.1f} GiB, more than "
                             f"the {max_bytes / 2**30:.1f} GiB allowed on this machine")

    def param_estimate(self) -> int:
        """Parameters of the model these sizes build (exact for GCDT below)."""
        C = self.n_embd
        block = 2 * 2 * C + (3 * C * C + 3 * C) + (C * C + C) + (4 * C * C + 4 * C) \
            + (4 * C * C + C)
        G = self.goal_dim
        embed = (1 + self.state_dim + 2 * G + G + 4) * C + self.max_timestep * C
        return embed + self.n_layer * block + 2 * C + (C * C + C) + (C * G + G)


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
        self.embed_state = nn.Linear(cfg.state_dim, cfg.n_embd)
        self.embed_goal = nn.Linear(2 * cfg.goal_dim, cfg.n_embd)
        self.embed_action = nn.Linear(cfg.goal_dim, cfg.n_embd)
        self.embed_time = nn.Embedding(cfg.max_timestep, cfg.n_embd)
        self.drop = nn.Dropout(cfg.dropout)
        self.blocks = nn.ModuleList([Block(cfg) for _ in range(cfg.n_layer)])
        self.ln_f = nn.LayerNorm(cfg.n_embd)
        self.head = nn.Sequential(nn.Linear(cfg.n_embd, cfg.n_embd), nn.GELU(),
                                  nn.Linear(cfg.n_embd, cfg.goal_dim))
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
        """rtg (B,K,1), states (B,K,S) with S = cfg.state_dim (31 for the paper's state, 13 for
        the subgoal observation, with two arms), goals (B,K,G) with G = cfg.goal_dim (6 with two
        arms), actions (B,K,G) as displacements in model units, timesteps (B,K). Returns
        (predicted displacements (B,K,G), loss)."""
        B, K, _ = states.shape
        cfg = self.cfg
        t = self.embed_time(timesteps.clamp(max=cfg.max_timestep - 1))  # (B, K, C)
        tools = states[..., :cfg.goal_dim]  # the state begins with every tool's xyz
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
