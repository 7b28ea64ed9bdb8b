"""End to end, problem -> plan -> subgoals -> actions: ``run`` plans a given problem and
executes the plan with the GCDT in the simulator, ``demo`` does it for a generated sandwich."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from sgdt.cli._common import (PLANNER, Decoding, Sim, closed_loop_of, collisions_text,
                              disturb_option, execution_of, json_option, look_every_option,
                              latency_option, open_loop_option, pose_noise_option,
                              randomize_physics_option, rocobench_option, rocobench_refusals,
                              rtg_alpha_option, rtg_beta_option, rtg_n_option, sim_option,
                              stdout, tracking_noise_option)
from sgdt.errors import EXIT_INVALID, EXIT_OK, SgdtError


def demo(
    items: int = typer.Option(8, help="Sandwich size: 5, 6 or 8."),
    seed: int = typer.Option(10000, help="Problem seed (held out from training)."),
    gif: Path = typer.Option(Path("runs/demo.gif"), help="Where to write the episode GIF."),
    planner: str = typer.Option("llm", help="llm or fast-downward-opt."),
) -> None:
    """The main job: generate a sandwich problem, plan it (LLM, validated, replanned, Fast
    Downward fallback), check reachability, execute it with the shipped GCDT, report, GIF."""
    from sgdt.pipeline import plan_and_execute
    from sgdt.sim.gif import write_gif
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import generate
    from sgdt.symbolic.validate import validate_steps

    problem = Problem(generate("sandwich", items=items, seed=seed))
    stdout(f"recipe    {' -> '.join(problem.spec.order)}")
    result = plan_and_execute(problem, planner=planner, render=True, seed=0)
    verdict = validate_steps(problem.pddl, result.plan)
    write_gif(gif, result.frames)
    print_result(result, False, gif)
    stdout(f"verdict   {verdict.explain().splitlines()[0]}; optimal length "
           f"{result.optimal_length}")
    raise typer.Exit(EXIT_OK if result.success and verdict.valid else EXIT_INVALID)


def run(
    problem: str = typer.Argument(..., help="PDDL problem file ('-' for stdin)."),
    domain: Optional[str] = typer.Option(None, help="PDDL domain (default: the shipped domain "
                                                    "named by the problem)."),
    planner: str = typer.Option("llm", help="llm or fast-downward-opt."),
    decoding: Optional[Decoding] = PLANNER.option("decoding"),
    model: Optional[str] = PLANNER.option("model"),
    adapter: Optional[str] = PLANNER.option("adapter"),
    replan_adapter: Optional[str] = PLANNER.option("replan_adapter"),
    guidance: Optional[str] = typer.Option(None, help="Operator guidance in words: compiled by "
                                           "the LLM into edits of the problem, which every "
                                           "plan and execution replan then obeys."),
    edits: Optional[str] = typer.Option(None, help="Edits of the problem as the guidance "
                                        "compiler writes them, ';'-separated: no model."),
    guidance_adapter: Optional[str] = PLANNER.option("guidance_adapter"),
    interactive: bool = typer.Option(False, help="Confirm the compiled guidance before "
                                     "anything moves, and read more guidance from standard "
                                     "input while the arms move, a line at a time."),
    checkpoint: Optional[Path] = typer.Option(None, help="GCDT checkpoint (default: the shipped "
                                              "one for the problem's task)."),
    seed: int = typer.Option(0, help="Seed of the LLM's sampling and of the episode."),
    as_json: bool = json_option(),
    gif: Optional[Path] = typer.Option(None, help="Write the episode as a GIF."),
    prompts: Optional[str] = PLANNER.option("prompts"),
    pose_noise: float = pose_noise_option(),
    tracking_noise: float = tracking_noise_option(),
    latency: int = latency_option(),
    randomize_physics: float = randomize_physics_option(),
    rtg_alpha: float = rtg_alpha_option(),
    rtg_beta: float = rtg_beta_option(),
    rtg_n: int = rtg_n_option(),
    disturb: str = disturb_option(),
    open_loop: bool = open_loop_option(),
    look_every: int = look_every_option(),
    parallel: bool = typer.Option(False, "--parallel", help="Steps of different arms at once "
                                  "where the plan's schedule allows (cube sorting), "
                                  "watched by the closed loop unless --open-loop."),
    sim: Sim = sim_option(),
    rocobench: Optional[Path] = rocobench_option(),
) -> None:
    """Plan and execute: LLM plan (validated, replanned, FD fallback), reachability, GCDT;
    the closed loop watches the scene and replans from it (unless --open-loop). With --sim
    rocobench: in RoCoBench's MuJoCo scene (cube sorting and sandwich making, open loop)."""
    from sgdt.symbolic.pddl import read_text
    from sgdt.symbolic.problem import Problem
    from sgdt.pipeline import plan_and_execute

    robustness, reward = execution_of(pose_noise, tracking_noise, latency, randomize_physics,
                                      rtg_alpha, rtg_beta, rtg_n)
    if problem == "-" and interactive:
        raise SgdtError("--interactive reads the operator's answers on standard input, so the "
                        "problem cannot come from it: pass a file")
    text, _ = read_text(problem, "problem") if problem == "-" else (problem, problem)
    parsed = Problem.of(text, domain)
    rocobench_refusals(sim, disturb, robustness, open_loop)
    if interactive and sim != Sim.pybullet:
        raise SgdtError("--interactive guidance while the arms move needs the closed loop, "
                        "which --sim rocobench does not have yet")
    kinds, watching = closed_loop_of(disturb, open_loop, look_every, parsed.family)
    if parallel and parsed.family != "sort":
        raise SgdtError("--parallel runs cube sorting's plans (three arms); the two-arm tasks' "
                        "plans run one step at a time")
    result = plan_and_execute(parsed, model=model, adapter=adapter, checkpoint=checkpoint,
                              guidance=guidance, edits=(edits or "").replace(";", "\n"),
                              confirm=_confirm if interactive else None,
                              guidance_during=_typed_lines() if interactive else None,
                              guidance_adapter=guidance_adapter,
                              replan_adapter=replan_adapter,
                              decoding=decoding and decoding.value, planner=planner,
                              render=gif is not None, seed=seed, prompts=prompts,
                              robustness=robustness, reward=reward,
                              monitor=watching is not None, disturb=kinds,
                              monitor_config=watching, parallel=parallel, sim=sim.value,
                              rocobench=rocobench)
    if gif:
        from sgdt.sim.gif import write_gif

        write_gif(gif, result.frames)
    print_result(result, as_json, gif)
    raise typer.Exit(EXIT_OK if result.success else EXIT_INVALID)


def _typed_lines():
    """Guidance typed on standard input while the episode runs, a line at a time: a daemon
    thread reads the lines once the episode has started (after any confirmation, which reads
    standard input too)."""
    import queue
    import sys
    import threading

    lines: queue.Queue = queue.Queue()
    started: list = []

    def read() -> None:
        for line in sys.stdin:
            if line.strip():
                lines.put(line.strip())

    def poll():
        if not started:
            started.append(threading.Thread(target=read, name="sgdt-guidance-input",
                                            daemon=True))
            started[0].start()
        try:
            return lines.get_nowait()
        except queue.Empty:
            return None
    return poll


def _confirm(compiled) -> bool:
    from sgdt.cli.symbolic import _confirm as ask

    return ask(compiled)


def print_result(result, as_json: bool, gif) -> None:
    """A pipeline Result on stdout: one JSON object, or a line per stage and per subgoal."""
    if as_json:
        data = result.to_dict()
        if gif:
            data["gif"] = str(gif)
        stdout(json.dumps(data))
        return
    stdout(f"problem   {result.problem}")
    if result.guidance:
        stdout("guidance  " + "; ".join(result.guidance["words"]))
    how = ""
    if result.planner.get("decoding"):
        adapter = result.planner.get("adapter")
        how = (f" ({result.planner['decoding']} decoding"
               f"{', adapter ' + Path(adapter).parent.name if adapter else ', no adapter'})")
    stdout(f"plan      {len(result.plan)} subgoals from {result.source}{how}, {result.replans} "
           f"replan(s), {result.timings['plan_seconds']:.1f} s")
    events = {e["subgoal"]: e for e in result.monitor.get("events", ())
              if e["kind"] != "guidance"}
    for e in result.monitor.get("events", ()):
        if e["kind"] == "guidance":
            stdout(f"guidance  at step {e['step']}: {e['text']!r}: "
                   + (f"refused: {e['refused']}" if e.get("refused") else
                      "; ".join(e["edits"])))
    for d in result.disturbances:
        what = d.get("item") or d.get("slot")
        stdout(f"disturbed {d['kind']} {what} at step {d['step']}"
               + (f" (to {d['side']}'s side)" if d.get("side") else ""))
    for k, o in enumerate(result.outcomes, 1):
        e = events.get(k - 1)
        if e is not None and e["kind"] == "replan":
            diff = ", ".join([f"+{f}" for f in e["added"]] + [f"-{f}" for f in e["removed"]])
            stdout(f"  replan at step {e['step']} ({e['trigger']}): {diff}")
            stdout("     " + (f"stopped: {e['stopped']}" if e.get("stopped") else
                              f"{len(e['plan'])} new subgoals from {e['source']}, "
                              f"{e['seconds']:.1f} s"))
        mark = "reached" if o["reached"] else "missed"
        at = "" if o["step"] is None else f" at step {o['step']}"
        stdout(f"  {k:>2}. {o['subgoal']:<36} {mark}{at}")
    tail = events.get(len(result.outcomes))
    if tail is not None and tail.get("stopped"):
        stdout(f"  replan at step {tail['step']} ({tail['trigger']}): stopped: {tail['stopped']}")
    where = "" if result.sim == "pybullet" else f" on the {result.sim} scene"
    stdout(f"execute   {result.steps} steps{where} with {result.checkpoint}, "
           f"{result.timings['execute_seconds']:.1f} s, "
           f"{result.timings['inference_ms_per_step']:.2f} ms per GCDT step")
    stdout(f"result    subgoals reached {result.subgoal_rate:.0%} (paper's metric), physical "
           f"success: {'yes' if result.success else 'no'} (placement "
           f"{'right' if result.placement_success else 'wrong'}, "
           f"{collisions_text(result.collisions)})")
    if result.monitor:
        stdout(f"monitor   {result.execution_replans} execution replan(s), "
               f"{result.monitor['regroundings']} regrounding(s), {result.monitor['looks']} "
               f"looks at {result.monitor['look_ms']:.1f} ms"
               + (f"; ended early: {result.stopped}" if result.stopped else ""))
    else:
        stdout("monitor   off (--open-loop)")
    if any(result.robustness.values()):
        from sgdt.sim.noise import Robustness

        stdout(f"under     {Robustness(**result.robustness).describe()}")
    if gif:
        stdout(f"gif       {gif}")
