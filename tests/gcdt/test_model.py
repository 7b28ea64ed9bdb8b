"""The GCDT model: the causal mask hides the action being predicted, and the goal token is
one of each step's tokens only when goals are used."""

from __future__ import annotations

import torch

from sgdt.gcdt.model import GCDT, GCDTConfig


def test_causal_mask_hides_the_current_action():
    torch.manual_seed(0)
    model = GCDT(GCDTConfig(context=4, n_embd=32, n_layer=1, n_head=2, dropout=0.0)).eval()
    B, K = 2, 4
    args = [torch.randn(B, K, 1), torch.randn(B, K, model.cfg.state_dim), torch.randn(B, K, 6)]
    actions = torch.randn(B, K, 6)
    t = torch.arange(K).repeat(B, 1)
    p1, _ = model(*args, actions, t)
    changed = actions.clone()
    changed[:, -1] += 10  # the action being predicted must not leak into its prediction
    p2, _ = model(*args, changed, t)
    assert torch.allclose(p1[:, -1], p2[:, -1], atol=1e-6)
    assert not torch.allclose(p1[:, -1], model(*args, actions * 0, t)[0][:, -1])
    ablation = GCDT(GCDTConfig(context=4, n_embd=32, n_layer=1, n_head=2, use_goals=False))
    assert ablation.tokens_per_step() == 3 and model.tokens_per_step() == 4
