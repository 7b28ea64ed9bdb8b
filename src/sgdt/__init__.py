"""sgdt: a symbolically-guided decision transformer for two-arm collaboration.

Data flows one way, through one subpackage per layer:

    symbolic  problem (PDDL) -> plan, validated; Fast Downward       sgdt.symbolic
    planner   the LLM drafts the plan, the validator judges it       sgdt.planner
    sim       plan -> subgoals -> numbers h(.); arms, rules, envs     sgdt.sim
    gcdt      subgoal tokens -> actions (the decision transformer)  sgdt.gcdt
    monitor   the scene -> its symbolic state; watch, replan mid-run  sgdt.monitor
    eval      episodes and plans -> reports beside the paper's      sgdt.eval

``pipeline.plan_and_execute`` and the CLI span them. The light API (loading, validating,
solving, generating problems) imports no heavy library; the simulator, the model and the LLM
load only when used. ``import sgdt`` makes the Gymnasium ids available (``gym.make
("sgdt/SandwichMaking-v0")``) without loading the simulator.
"""

from __future__ import annotations


__version__ = "0.1.0"

__all__ = ["load_task", "parse_task", "validate", "solve", "generate", "plan_and_execute",
           "plan_with_llm", "__version__"]


def __getattr__(name: str):
    # Lazy: `import sgdt` stays cheap, and each name pulls in only its own module.
    if name in ("load_task", "parse_task"):
        from sgdt.symbolic import pddl

        return getattr(pddl, name)
    if name == "validate":
        from sgdt.symbolic.validate import validate

        return validate
    if name == "solve":
        from sgdt.symbolic.solve import solve

        return solve
    if name == "generate":
        from sgdt.symbolic.problems import generate

        return generate
    if name == "plan_with_llm":
        from sgdt.planner.loop import plan_with_llm

        return plan_with_llm
    if name == "plan_and_execute":
        from sgdt.pipeline import plan_and_execute

        return plan_and_execute
    raise AttributeError(f"module 'sgdt' has no attribute {name!r}")


# The Gymnasium ids: registered now if Gymnasium is loaded, else as soon as it is imported.
# Nothing heavy loads here (not even Gymnasium).
from sgdt.sim.registration import register_when_imported as _register_when_imported  # noqa: E402

_register_when_imported()
