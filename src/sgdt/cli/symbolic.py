"""The symbolic commands: a problem in PDDL (``problem``), a plan for it (``plan``, by Fast
Downward or the LLM planner) and the verdict on a plan (``validate``)."""

from __future__ import annotations

import json
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from sgdt.cli._common import (PLANNER, Decoding, Task, json_option, stderr, stdout,
                              task_argument)
from sgdt.errors import EXIT_INVALID, EXIT_OK, SgdtError
from sgdt.symbolic.tasks import family


class Format(str, Enum):
    verbs = "verbs"
    pddl = "pddl"


class Planner(str, Enum):
    fd = "fast-downward"
    fd_opt = "fast-downward-opt"
    llm = "llm"


def problem(
    task: Task = task_argument(Task),
    items: int = typer.Option(6, "--items", help="Recipe length for sandwich: 5, 6 or 8."),
    recipe: Optional[str] = typer.Option(None, help="bacon, vegetarian, beef_patty, ham, full."),
    change: int = typer.Option(0, help="Replace this many middle items with foods not in the "
                                       "recipe (0-3)."),
    unseen: bool = typer.Option(False, help="Draw the replacements from foods no training "
                                "episode contains (lettuce, onion rings, fried egg, avocado)."),
    layout: Optional[str] = typer.Option(None, help="Sorting: 'any' placement of the cubes "
                                         "(the default), 'roco' (RoCo's rule: every cube far "
                                         "from its target; held out for validation and test) "
                                         "or 'far' (a cube handed over twice)."),
    seed: int = typer.Option(0, help="Seed for the layout and the shuffle."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write here, not stdout."),
) -> None:
    """Generate a PDDL problem for an episode of a task family."""
    from sgdt.symbolic.problems import generate

    kwargs = {"seed": seed}
    if unseen and not change:
        raise SgdtError("--unseen needs --change K: the number of items to swap")
    fam = family(task.value)
    kwargs.update(fam.take(items=items, recipe=recipe, change=change, unseen=unseen))
    if (unseen or change) and "change" not in fam.options:
        raise SgdtError(f"--change and --unseen swap sandwich recipe items; {task.value} has no "
                        "recipe")
    if layout is not None:
        kwargs["layout"] = layout
    text = generate(task.value, **kwargs).to_pddl()
    if output:
        from sgdt.io import atomic_write_text

        atomic_write_text(output, text)
    else:
        stdout(text)


def validate(
    domain: str = typer.Argument(..., help="PDDL domain file ('-' for stdin)."),
    problem: str = typer.Argument(..., help="PDDL problem file ('-' for stdin)."),
    plan: str = typer.Argument(..., help="Plan file, IPC '(a x y)' or verb 'A x y' lines "
                                         "('-' for stdin)."),
    as_json: bool = json_option(),
    optimal: bool = typer.Option(False, "--optimal", help="Also compare with Fast Downward's "
                                                          "optimal length."),
    timeout: float = typer.Option(60.0, help="Seconds for the optimal planner."),
    rounds: bool = typer.Option(False, "--rounds", help="Also say which steps of a valid plan "
                                "can run at once (rounds of steps of different arms that touch "
                                "nothing in common) and the makespan."),
) -> None:
    """Validate a plan. Exit 0 valid, 1 invalid, 2 unreadable input."""
    from sgdt.symbolic.pddl import load_task, read_text
    from sgdt.symbolic.validate import validate as run

    if [domain, problem, plan].count("-") > 1:
        raise SgdtError("only one of DOMAIN, PROBLEM, PLAN can be '-' (standard input)")
    pddl = load_task(domain, problem)
    plan_text, plan_src = read_text(plan if plan == "-" else Path(plan), "plan")
    verdict = run(pddl, plan_text, plan_src)
    if optimal:
        from sgdt.symbolic.solve import optimal_length

        verdict.optimal_length = optimal_length(pddl, timeout)
        verdict.optimal = verdict.valid and verdict.plan_length == verdict.optimal_length
    report = verdict.to_dict()
    text = verdict.explain()
    if rounds and not verdict.valid:
        text += "\nno rounds: only a valid plan is scheduled"
    if rounds and verdict.valid:
        from sgdt.symbolic.plan import parse_plan
        from sgdt.symbolic.schedule import schedule

        sched = schedule(parse_plan(plan_text, pddl, plan_src), pddl)
        report["schedule"] = sched.to_dict()
        text += f"\n{sched.makespan} round(s) for {len(sched.plan)} step(s):\n" + "\n".join(
            f"  {k}: " + " | ".join(s.verb() for s in r) for k, r in enumerate(sched.rounds, 1))
    stdout(json.dumps(report) if as_json else text)
    raise typer.Exit(EXIT_OK if verdict.valid else EXIT_INVALID)


def _family_adapter(problem: str) -> str:
    """The shipped adapter of the problem file's task family (the default one for stdin or an
    unreadable file: the planner reports what is wrong with it)."""
    from sgdt.planner.adapter import DEFAULT_ADAPTER, family_adapter

    if problem == "-":
        return DEFAULT_ADAPTER
    try:
        return family_adapter(Path(problem).read_text(encoding="utf-8", errors="replace"))
    except OSError:
        return DEFAULT_ADAPTER


def plan(
    domain: str = typer.Argument(..., help="PDDL domain file."),
    problem: str = typer.Argument(..., help="PDDL problem file."),
    planner: Planner = typer.Option(Planner.fd_opt, help="fast-downward, fast-downward-opt or "
                                                         "llm."),
    timeout: float = PLANNER.option("timeout"),
    fmt: Format = typer.Option(Format.verbs, "--format", help="verbs or pddl."),
    as_json: bool = json_option(),
    decoding: Optional[Decoding] = PLANNER.option("decoding"),
    model: Optional[str] = PLANNER.option("model"),
    adapter: Optional[str] = PLANNER.option("adapter"),
    guidance: Optional[str] = typer.Option(None, help="Operator guidance in words: compiled by "
                                           "the LLM into edits of the problem, which every "
                                           "plan then obeys (refused, exit 1, when it cannot "
                                           "be followed)."),
    edits: Optional[str] = typer.Option(None, help="Edits of the problem as the guidance "
                                        "compiler writes them, one a line or ';'-separated "
                                        "('PLACE milk bin_back_left; FIRST bob'): no model."),
    guidance_adapter: Optional[str] = PLANNER.option("guidance_adapter"),
    max_replans: int = PLANNER.option("max_replans"),
    interactive: bool = typer.Option(False, help="Confirm the compiled guidance, and ask the "
                                                 "operator for guidance after each failed "
                                                 "attempt."),
    seed: int = PLANNER.option("seed"),
    prompts: Optional[str] = PLANNER.option("prompts"),
    speculative: bool = PLANNER.option("speculative"),
) -> None:
    """Plan a problem with Fast Downward or the LLM planner. Exit 0 solved, 1 guidance
    refused, 3 unsolvable, 4 timed out, 5 unsupported."""
    from sgdt.planner.loop import PlannerConfig

    config = PlannerConfig(decoding=decoding and decoding.value, model=model,
                           max_replans=max_replans, seed=seed, timeout=timeout,
                           adapter=adapter, prompts=prompts,
                           speculative=speculative, guidance_adapter=guidance_adapter)
    if planner == Planner.llm:
        from sgdt.planner.backend import preload_llm
        from sgdt.planner.loop import plan_with_llm

        # the model loads while unified-planning is imported and Fast Downward runs (and the
        # planner's model while the compiler writes the guidance's edits)
        loading = preload_llm(model=config.model, n_ctx=config.n_ctx, seed=config.seed,
                              adapter=config.adapter, default_adapter=_family_adapter(problem))
        try:
            pddl, compiled = _guided_task(domain, problem, guidance, edits, config, interactive)
            ask = _ask_operator if interactive else None
            result = plan_with_llm(pddl, config, guidance=guidance, ask_guidance=ask)
        finally:
            loading.join()
        if compiled is not None:
            _obeys(result.plan, compiled)
            result.extra["guidance"] = compiled.to_dict()
        if as_json:
            stdout(json.dumps(result.to_dict()))
        else:
            stdout(result.plan.text(fmt.value))
            stderr(result.summary())
        return
    pddl, compiled = _guided_task(domain, problem, guidance, edits, config, interactive)
    from sgdt.symbolic.solve import solve

    solution = solve(pddl, planner.value, timeout)
    if compiled is not None:
        _obeys(solution.plan, compiled)
    if as_json:
        stdout(json.dumps({"plan": solution.plan.verbs(),
                           "length": solution.length, "optimal": solution.optimal,
                           "status": solution.status, "planner": solution.planner,
                           "seconds": round(solution.seconds, 3),
                           **({"guidance": compiled.to_dict()} if compiled else {})}))
    else:
        stdout(solution.plan.text(fmt.value))


def _guided_task(domain: str, problem: str, guidance, edits, config, interactive: bool):
    """(the parsed task to plan, the compiled guidance or None): the problem as the guidance
    changes it, its edits said on stderr (asked to confirm with ``--interactive``)."""
    if not guidance and not edits:
        return _load_task(domain, problem), None
    from sgdt.planner.compile import guide
    from sgdt.symbolic.problem import Problem

    base = Problem.load(problem, domain)
    compiled = guide(base, guidance, (edits or "").replace(";", "\n"), config=config,
                     reaches=_reaches, confirm=_confirm if interactive else None,
                     timeout=config.timeout)
    if not interactive:
        stderr(compiled.summary())
    return compiled.problem.pddl, compiled


def _obeys(plan, compiled) -> None:
    """The independent check of a plan against the accepted edits; a plan of the changed
    problem always passes it, so a failure is a bug (exit 70), never a plan printed."""
    from sgdt.symbolic.guidance import violations

    wrong = violations(plan, compiled.problem.edits)
    if wrong:
        raise RuntimeError("a plan that disobeys the accepted guidance: " + "; ".join(wrong))


def _reaches(spec, item: str, robot: str):
    from sgdt.sim.reach import item_reach  # the arms' kinematics: only for an assignment

    return item_reach(spec, item, robot)


def _confirm(compiled) -> bool:
    stderr("the guidance means:")
    for line, words in zip(compiled.edits, compiled.words()):
        stderr(f"  {line.line():<32} {words}")
    try:
        stderr("follow it? [y/N] ")  # (on stderr: stdout may carry --json)
        return input().strip().lower() in ("y", "yes")
    except EOFError:
        return False


def _load_task(domain: str, problem: str):
    from sgdt.symbolic.pddl import load_task

    return load_task(domain, problem)


def _ask_operator(attempt: int, reason: str) -> str | None:
    """The operator's guidance after a failed attempt (``plan --interactive``), or None."""
    stderr(f"attempt {attempt} failed: {reason}")
    try:
        stderr("guidance for the next attempt (empty to keep going): ")
        return input().strip() or None
    except EOFError:
        return None
