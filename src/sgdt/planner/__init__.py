"""The neuro-symbolic planner: a local LLM drafts the plan, the symbolic layer judges it.

Prompts from the editable templates (``prompts``), the llama.cpp backend and its crash probe
(``backend``, ``probe``), the shipped LoRA adapter and its checks (``adapter``), grammars that
constrain decoding (``grammar``), the tolerant reader of the model's text (``parse``), the
replan loop with the optimal fallback (``loop``: the paper's Section III-A) and the adapter's
distillation from Fast Downward's plans (``distill``). Builds on ``sgdt.symbolic`` only.
"""

from __future__ import annotations

__all__ = ["DECODINGS", "PlannerConfig", "PlanResult", "plan_with_llm"]


def __getattr__(name: str):
    if name in __all__:
        from sgdt.planner import loop

        return getattr(loop, name)
    raise AttributeError(f"module 'sgdt.planner' has no attribute {name!r}")
