"""problem → plan → subgoals → actions → report: ``sgdt.plan_and_execute``."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional, Union

from sgdt.data import data_dir
from sgdt.errors import InputError, ResourceError
from sgdt.gcdt.rollout import InferenceReward, check_arms, run_gcdt
from sgdt.gcdt.train import load_model
from sgdt.monitor.watch import (MonitorConfig, Said, Watcher, fast_downward_replanner,
                                guidance_source, llm_replanner)
from sgdt.sim.disturb import Disturb
from sgdt.sim.encoder import arm_names
from sgdt.sim.noise import Robustness
from sgdt.sim.reach import check_reach, feasibility_check
from sgdt.symbolic.guidance import violations
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.problem import Problem
from sgdt.symbolic.problems import TaskSpec


@dataclass
class Result:
    """What plan_and_execute returns; ``to_dict`` is the JSON of ``sgdt run``."""

    plan: Plan
    source: str  # "llm", "fallback" or "fast-downward-opt"
    replans: int
    attempts: list[dict]
    outcomes: list[dict]  # per subgoal: reached (paper's 0.1), completed, step
    subgoal_rate: float
    success: bool
    steps: int
    seconds: float
    timings: dict = field(default_factory=dict)
    frames: list = field(default_factory=list, repr=False)
    problem: str = ""
    optimal_length: Optional[int] = None  # Fast Downward's optimum, when the planner knows it
    checkpoint: str = ""  # the GCDT that executed the plan
    planner: dict = field(default_factory=dict)  # model, adapter and decoding of the LLM
    placement_success: bool = False  # the items placed right, collisions or not
    contact_success: bool = False  # RoCo's looser check: each item touching the one before it
    collisions: dict = field(default_factory=dict)  # by kind: arm-arm, arm-fixture, arm-item
    robustness: dict = field(default_factory=dict)  # the disturbances the episode met
    rtg_rules: dict = field(default_factory=dict)  # the return-to-go rules' α, β and n
    monitor: dict = field(default_factory=dict)  # the execution monitor's looks and replans
    disturbances: list = field(default_factory=list)  # what happened to the scene, when
    stopped: Optional[str] = None  # why the episode ended early: the goal became unreachable
    executed_plan: list = field(default_factory=list)  # the subgoals run, replans included
    guidance: dict = field(default_factory=dict)  # the compiled guidance: its edits, in words
    placement_faults: list = field(default_factory=list)  # what keeps the placement from right
    sim: str = "pybullet"  # the simulator the plan ran in

    @property
    def execution_replans(self) -> int:
        """Plans made mid-episode from the perceived state (not counting planning replans)."""
        return int(self.monitor.get("execution_replans", 0))

    def to_dict(self) -> dict[str, Any]:
        return {"problem": self.problem, "plan": self.plan.verbs(), "source": self.source,
                "replans": self.replans, "attempts": self.attempts,
                "subgoal_rate": self.subgoal_rate, "success": self.success,
                "placement_success": self.placement_success,
                "contact_success": self.contact_success, "collisions": self.collisions,
                "steps": self.steps,
                "seconds": round(self.seconds, 3), "timings": self.timings,
                "optimal_length": self.optimal_length, "checkpoint": self.checkpoint,
                "planner": self.planner, "outcomes": self.outcomes,
                "robustness": self.robustness, "rtg_rules": self.rtg_rules,
                "execution_replans": self.execution_replans, "monitor": self.monitor,
                "disturbances": self.disturbances, "stopped": self.stopped,
                "executed_plan": self.executed_plan, "guidance": self.guidance,
                "placement_faults": self.placement_faults, "sim": self.sim}


def default_checkpoint(family: str = "sandwich") -> Path:
    """The shipped GCDT for a task family, the family's ``gcdt_checkpoint``:
    checkpoints/default (sandwich making) or, for grocery packing, checkpoints/grocery (the
    default fine-tuned on grocery episodes)."""
    from sgdt.symbolic.tasks import family as family_of

    name, _, script = family_of(family).gcdt_checkpoint.partition(":")
    if not name:
        raise ResourceError(f"no GCDT is shipped for the {family} task; pass --checkpoint")
    path = data_dir("checkpoints") / name
    if not (path / "model.safetensors").is_file():
        raise ResourceError(f"no shipped checkpoint at checkpoints/{name}; train one with "
                            f"scripts/retrain/{script} or pass --checkpoint", source=str(path))
    return path


def _live_compiler(config):
    """(the problem as it stands, the operator's words) -> (the changed problem, its edits),
    for guidance during the episode: the same compiler and checks as before it."""
    def compile_live(problem: Problem, words) -> tuple[Problem, list[str]]:
        from sgdt.planner.compile import guide
        from sgdt.sim.reach import item_reach

        if isinstance(words, Said):  # compiled and confirmed already: checked again, no model
            compiled = guide(problem, None, words.edits, reaches=item_reach)
        else:
            compiled = guide(problem, words, config=config, reaches=item_reach)
        return compiled.problem, [e.line() for e in compiled.edits]
    return compile_live


def plan_and_execute(problem: Union[str, Path, TaskSpec, Problem], *,
                     model: Optional[str] = None,
                     adapter: Optional[str] = None,
                     checkpoint: Optional[Union[str, Path]] = None,
                     guidance: Union[str, Callable[[], Optional[str]], Any, None] = None,
                     decoding: Optional[str] = None,
                     planner: str = "llm", domain: Optional[Union[str, Path]] = None,
                     render: bool = False, seed: int = 0, max_replans: int = 5,
                     prompts: Optional[Union[str, Path]] = None,
                     robustness: Optional[Robustness] = None,
                     reward: Optional[InferenceReward] = None,
                     monitor: bool = True, disturb: Union[str, Disturb, None] = None,
                     monitor_config: Optional[MonitorConfig] = None,
                     replan_adapter: Optional[str] = None,
                     edits: Optional[str] = None,
                     guidance_during: Any = None,
                     guidance_adapter: Optional[str] = None,
                     confirm: Optional[Callable[[Any], bool]] = None,
                     observer: Any = None, parallel: bool = False, sim: str = "pybullet",
                     rocobench: Optional[Union[str, Path]] = None) -> Result:
    """Plan ``problem`` (a PDDL path or text, a TaskSpec from the generator, or a Problem),
    check that every subgoal is reachable (an unreachable one goes back to the LLM as a replan
    reason), then execute the plan with the GCDT in the simulator and report. ``prompts``: a
    folder of prompt templates for the LLM instead of the shipped ones; ``robustness``: the
    disturbances the execution meets (default none); ``reward``: the return-to-go rules'
    constants (default the paper's). ``monitor``: watch the scene and replan from the
    perceived state when it departs from the plan (the closed loop, :mod:`sgdt.monitor.watch`;
    False: open loop, as before it); ``disturb``: disturbances the episode meets (``"knock"``,
    ``"drop,move"``, see :mod:`sgdt.sim.disturb`); ``monitor_config``: how the monitor
    watches. Execution replans use the same planner as the first plan, with the adapter
    ``replan_adapter`` (default: the shipped mid-task one where ``adapter`` is the default;
    see :class:`sgdt.planner.loop.PlannerConfig`). ``guidance``: the operator's words,
    compiled by the LLM into edits of the problem (``edits``: edit lines given as they are,
    see :mod:`sgdt.symbolic.guidance`), which the first plan, every execution replan and
    Fast Downward's fallback obey; ``confirm(compiled)`` may refuse them. Guidance that
    cannot be followed raises GuidanceRefused before anything moves. ``guidance`` may also be
    a callable (asked at every step for text or None) or a queue: guidance while the arms
    move, compiled against the problem as it stands and replanned from the perceived state
    (refused guidance is recorded in the monitor's events and changes nothing);
    ``guidance_during``: such a source beside guidance text for the start;
    ``guidance_adapter``: the compiler's adapter (default the shipped one). ``observer``:
    who looks on (the operator's console): ``observer.planned(info)`` once the plan is
    made (its steps, source, replans and attempts), then the rollout's hooks
    (:func:`sgdt.gcdt.rollout.run_gcdt`). ``parallel``: steps of different arms at once where
    the plan's schedule allows (cube sorting), watched as one step at a time is: the monitor
    expects the state of the order the steps complete in, and a replan's plan runs with its
    own schedule. ``sim``: the simulator (``rocobench``: RoCoBench's MuJoCo scene from the
    RoCo checkout ``rocobench``, else ``$SGDT_ROCOBENCH``; open loop, undisturbed so far)."""
    from sgdt.sim.env import CollabEnv

    start = time.perf_counter()
    robustness, reward = robustness or Robustness(), reward or InferenceReward()
    disturb = Disturb.parse(disturb)
    monitor_config = monitor_config or MonitorConfig()
    problem = Problem.of(problem, domain)
    disturb.check_task(problem.family)
    from sgdt.sim.backend import env_sim

    simulator = env_sim(sim)  # what the scene cannot run is refused before any model loads
    simulator.check(problem.family, disturb=disturb.active, robustness=robustness.active,
                    gui=False, parallel=parallel, monitor=monitor)
    rocobench = simulator.assets(None if rocobench is None else str(rocobench))
    checkpoint = Path(checkpoint) if checkpoint else default_checkpoint(problem.family)
    net = load_model(checkpoint)
    check_arms(net.cfg, problem.family, len(arm_names(problem.family)))  # before any planning
    t_plan = time.perf_counter()
    attempts: list[dict] = []
    from sgdt.planner.loop import PlannerConfig, plan_with_llm  # at call time: tests stand in

    config = PlannerConfig(decoding=decoding, model=model, seed=seed,
                           max_replans=max_replans, adapter=adapter,
                           replan_adapter=replan_adapter,
                           prompts=str(prompts) if prompts else None,
                           guidance_adapter=guidance_adapter)
    live = None
    if guidance is not None and not isinstance(guidance, str):
        if guidance_during is not None:
            raise InputError("guidance during execution comes from one source")
        guidance, guidance_during = None, guidance
    if guidance_during is not None:
        if not monitor:
            raise InputError("guidance during execution needs the closed loop (monitor=True)")
        live = guidance_source(guidance_during)
    compiled = None
    if guidance or edits:
        from sgdt.planner.compile import guide
        from sgdt.sim.reach import item_reach

        compiled = guide(problem, guidance, edits, config=config, reaches=item_reach,
                         confirm=confirm)
        problem = compiled.problem
    spec = problem.spec
    if planner == "llm":
        replanner = llm_replanner(config, guidance)
        result = plan_with_llm(problem.pddl, config, guidance=guidance,
                               feasibility=feasibility_check(spec))
        plan, source, replans = result.plan, result.source, result.replans
        optimum = result.optimal_length
        attempts = [asdict(a) for a in result.attempts]
        planner_info = {"model": result.model, "adapter": result.adapter,
                        "decoding": result.decoding}
    elif planner in ("fast-downward-opt", "fast-downward"):
        from sgdt.symbolic.solve import solve

        solution = solve(problem.pddl, planner)
        replanner = fast_downward_replanner
        plan, source, replans = solution.plan, planner, 0
        planner_info = {"model": None, "adapter": None, "decoding": None}
        optimum = solution.length if solution.optimal else None
        unreachable = check_reach(spec, plan)
        if unreachable:
            raise InputError("the plan is not reachable: " +
                             "; ".join(u.sentence() for u in unreachable[:3]))
    else:
        raise InputError(f"unknown planner {planner!r}; choose llm or fast-downward-opt")
    plan_seconds = time.perf_counter() - t_plan
    if compiled is not None and (wrong := violations(plan, compiled.problem.edits)):
        # the changed problem makes this impossible; were it to happen, nothing moves
        raise RuntimeError("a plan that disobeys the accepted guidance reached execution: "
                           + "; ".join(wrong))
    if observer is not None:
        observer.planned({"plan": plan.verbs(), "source": source, "replans": replans,
                          "attempts": attempts, "optimal_length": optimum,
                          "seconds": round(plan_seconds, 3),
                          "guidance": compiled.to_dict() if compiled else {}})
    env = CollabEnv(task=problem.family, problem=problem, plan=plan,
                    render_mode="rgb_array" if render else None, check_plan=False,
                    obs=net.cfg.obs, robustness=robustness, disturb=disturb, parallel=parallel,
                    sim=sim, rocobench=rocobench)
    watch = Watcher(replanner, monitor_config, seed=seed, guidance=live,
                    compile_guidance=_live_compiler(config) if live else None) \
        if monitor else None
    loading = None
    if monitor and planner == "llm":  # the replans' model loads while the episode starts
        from sgdt.monitor.watch import replan_adapter as adapter_of_replans
        from sgdt.planner.backend import preload_llm

        name, default = adapter_of_replans(config)
        loading = preload_llm(model=config.model, n_ctx=config.n_ctx, seed=config.seed,
                              adapter=name, default_adapter=default)
    compiler_loading = None
    if live is not None:  # and the compiler's, so the first words need not wait for it
        from sgdt.planner.backend import preload_llm
        from sgdt.planner.compile import compiler_llm_settings, require_compiler

        require_compiler(config)  # a missing adapter stops here, not at every word

        compiler_loading = preload_llm(**compiler_llm_settings(config))
    t_exec = time.perf_counter()
    try:
        report = run_gcdt(env, net, seed=seed, record=render, reward=reward, watch=watch,
                          observer=observer)
    finally:
        env.close()
        for thread in (loading, compiler_loading):
            if thread is not None:
                thread.join()
    return Result(plan, source, replans, attempts, report["outcomes"], report["subgoal_rate"],
                  report["success"], report["steps"], time.perf_counter() - start,
                  {"plan_seconds": round(plan_seconds, 3),
                   "execute_seconds": round(time.perf_counter() - t_exec, 3),
                   "inference_ms_per_step": round(report["inference_ms_per_step"], 3)},
                  report.get("frames", []), spec.name, optimum, str(checkpoint), planner_info,
                  placement_success=report["placement_success"],
                  contact_success=report["contact_success"], collisions=report["collisions"],
                  robustness=robustness.to_dict(), rtg_rules=reward.constants(),
                  monitor=report.get("monitor", {}), disturbances=report["disturbances"],
                  stopped=report["stopped"], executed_plan=report["plan_steps"],
                  guidance=compiled.to_dict() if compiled else {},
                  placement_faults=report.get("placement_faults", []), sim=sim)
