"""sgdt: a symbolically-guided decision transformer for two-arm collaboration.

Data flows one way: problem -> plan -> subgoals -> actions -> report. The light API
(loading, validating, solving, generating problems) imports no heavy library; the
simulator, the model and the LLM load only when used.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["load_task", "parse_task", "validate", "solve", "generate", "plan_and_execute",
           "plan_with_llm", "__version__"]


def __getattr__(name: str):
    # Lazy: `import sgdt` stays cheap, and each name pulls in only its own module.
    if name in ("load_task", "parse_task"):
        from sgdt import pddl

        return getattr(pddl, name)
    if name == "validate":
        from sgdt.validate import validate

        return validate
    if name == "solve":
        from sgdt.solve import solve

        return solve
    if name == "generate":
        from sgdt.problems import generate

        return generate
    if name == "plan_with_llm":
        from sgdt.planner import plan_with_llm

        return plan_with_llm
    if name == "plan_and_execute":
        from sgdt.pipeline import plan_and_execute

        return plan_and_execute
    raise AttributeError(f"module 'sgdt' has no attribute {name!r}")
