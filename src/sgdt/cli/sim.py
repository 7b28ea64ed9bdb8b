"""The simulator's commands: ``check-reach`` (can the arms reach every subgoal of a plan?),
``simulate`` (the scripted expert's episodes) and ``collect`` (its perturbed trajectories as a
Minari dataset, the GCDT's training data)."""

from __future__ import annotations

import json
import os
from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from sgdt.cli._common import (Family, Sim, Task, address_option, backend_of, backend_option,
                              closed_loop_of, collisions_text, disturb_option, json_option,
                              latency_option, look_every_option, open_loop_option,
                              pose_noise_option, progress, randomize_physics_option,
                              rocobench_option, rocobench_refusals, sim_option, stdout,
                              task_argument, tracking_noise_option)
from sgdt.errors import EXIT_INVALID, EXIT_OK, SgdtError
from sgdt.symbolic.tasks import family


class Obs(str, Enum):
    paper = "paper"
    subgoal = "subgoal"


def check_reach(
    problem: str = typer.Argument(..., help="A generated PDDL problem (carries its layout)."),
    plan: str = typer.Argument(..., help="Plan file ('-' for stdin)."),
    as_json: bool = json_option(),
) -> None:
    """Check that every subgoal of a plan is reachable (workspace and Pinocchio IK).
    Exit 0 all reachable, 1 some unreachable, 2 unreadable input."""
    from sgdt.sim.reach import check_reach as run, to_dicts
    from sgdt.symbolic.pddl import load_task, read_text
    from sgdt.symbolic.plan import parse_plan
    from sgdt.symbolic.problem import spec_from_layout

    pddl = load_task(None, problem)
    # a problem without its layout comments does not pin the scene down: refused
    spec = spec_from_layout(pddl.problem_text, pddl.problem_source)
    plan_text, plan_src = read_text(plan if plan == "-" else Path(plan), "plan")
    steps = parse_plan(plan_text, pddl, plan_src)
    problems = run(spec, steps)
    if as_json:
        stdout(json.dumps({"reachable": not problems, "subgoals": len(steps),
                           "unreachable": to_dicts(problems)}))
    else:
        stdout(f"all {len(steps)} subgoals reachable" if not problems else
               "\n".join(["UNREACHABLE:"] + [f"  - {p.sentence()}" for p in problems]))
    raise typer.Exit(EXIT_OK if not problems else EXIT_INVALID)


def simulate(
    task: Task = task_argument(Task),
    items: int = typer.Option(6, help="Sandwich size: 5, 6 or 8."),
    layout: Optional[str] = typer.Option(None, help="Sorting's layouts: any, roco or far (see "
                                         "'sgdt problem')."),
    seed: int = typer.Option(0, help="Seed of the first episode (then seed+1, ...)."),
    episodes: int = typer.Option(1, help="Number of episodes."),
    expert: bool = typer.Option(True, "--expert/--no-expert", help="Run the scripted expert."),
    as_json: bool = json_option(),
    gif: Optional[Path] = typer.Option(None, help="Write the first episode as a GIF."),
    disturb: str = disturb_option(),
    open_loop: bool = open_loop_option(),
    look_every: int = look_every_option(),
    pose_noise: float = pose_noise_option(),
    tracking_noise: float = tracking_noise_option(),
    latency: int = latency_option(),
    randomize_physics: float = randomize_physics_option(),
    sim: Sim = sim_option(),
    rocobench: Optional[Path] = rocobench_option(),
    waypoints: bool = typer.Option(False, "--waypoints", help="With --sim rocobench: sgdt's "
                                   "waypoint expert through the env (the way the GCDT's data "
                                   "and actions go: sorting and sandwich making, one step at a "
                                   "time), instead of "
                                   "RoCoBench's own tuned expert."),
    parallel: bool = typer.Option(False, "--parallel", help="Steps of different arms at once "
                                  "where the plan's schedule allows (see 'sgdt validate "
                                  "--rounds'); cube sorting; in PyBullet, watched by the closed "
                                  "loop unless --open-loop."),
) -> None:
    """Run the scripted expert in the simulator and report success; with --disturb,
    under disturbances, watched by the closed loop (Fast Downward replans) unless
    --open-loop. With --sim rocobench: in RoCoBench's MuJoCo scene, judged by RoCo's check."""
    import statistics
    import time

    if not expert:
        raise SgdtError("only --expert is available here; run a trained model with 'sgdt run' "
                        "or 'sgdt evaluate'")
    if episodes < 1:
        raise SgdtError("--episodes must be at least 1")
    if parallel and task.value != "sort":
        raise SgdtError("--parallel runs cube sorting's plans (three arms); the two-arm tasks' "
                        "plans run one step at a time")
    from sgdt.sim.noise import Robustness

    robustness = Robustness(pose_noise=pose_noise, tracking_noise=tracking_noise,
                            latency=latency, randomize_physics=randomize_physics)
    rocobench_refusals(sim, disturb, robustness)
    if sim == Sim.rocobench:
        if not waypoints:
            _simulate_rocobench(task.value, items, seed, episodes, as_json, gif, rocobench,
                                layout, parallel)
            return
        if parallel:
            raise SgdtError("--waypoints runs one step at a time for now (issue 31)")
        open_loop = True  # the closed loop's perception reads the PyBullet scene only
    elif waypoints:
        raise SgdtError("--waypoints is for --sim rocobench: on PyBullet the waypoint expert is "
                        "the one that runs")
    from sgdt.sim.tasks import scene_task

    scene_task(task.value)  # a family without a PyBullet scene is refused, with the way out
    if layout is not None and "layout" not in family(task.value).options:
        raise SgdtError("--layout draws sorting layouts; this task has none")

    from sgdt.sim.env import CollabEnv, collision_summary
    from sgdt.sim.expert import run_episode

    kinds, watching = closed_loop_of(disturb, open_loop, look_every, task.value)
    start = time.perf_counter()
    # the family's variant: a sorting layout rule (TaskSpec.recipe)
    env = CollabEnv(task=task.value, items=items, recipe=layout,
                    render_mode="rgb_array" if gif else None, disturb=kinds, parallel=parallel,
                    robustness=robustness, sim=sim.value, rocobench=rocobench)
    runs = []
    for k in range(episodes):
        watch = None
        if watching is not None:
            from sgdt.monitor.watch import Watcher

            watch = Watcher(config=watching, seed=seed + k)
        report = run_episode(env, seed=seed + k, record=bool(gif) and k == 0, watch=watch)
        if gif and k == 0:
            from sgdt.sim.gif import write_gif

            write_gif(gif, report["frames"])
        report.pop("frames", None)
        runs.append(report)
    env.close()
    summary = {"task": task.value, "sim": sim.value,
               "items": family(task.value).items_of(items),
               "episodes": episodes,
               "success_rate": sum(r["success"] for r in runs) / episodes,
               **collision_summary(runs),
               "subgoal_rate": statistics.fmean(r["subgoal_rate"] for r in runs),
               "mean_steps": statistics.fmean(r["steps"] for r in runs),
               "seconds": round(time.perf_counter() - start, 3),
               "disturb": kinds.to_dict(), "robustness": robustness.to_dict(),
               "monitor": watching is not None,
               "execution_replans": sum(r.get("monitor", {}).get("execution_replans", 0)
                                        for r in runs),
               "stopped": {seed + k: r["stopped"] for k, r in enumerate(runs) if r["stopped"]},
               **_episodes(runs, seed, gif)}
    if as_json:
        stdout(json.dumps(summary))
    else:
        checks = (f"by RoCo's check {summary['placement_success_rate']:.0%}"
                  if sim == Sim.rocobench else
                  f"placement alone {summary['placement_success_rate']:.0%}, by RoCo's looser "
                  f"contact check {summary['contact_success_rate']:.0%}")
        stdout(f"{task.value}: {episodes} episode(s), physical success "
               f"{summary['success_rate']:.0%} ({checks}; "
               f"{collisions_text(summary['collisions_per_episode'])}), subgoals reached "
               f"{summary['subgoal_rate']:.1%}, mean {summary['mean_steps']:.1f} steps, "
               f"{summary['seconds']:.1f} s")
        if robustness.active:
            stdout(f"departing from the ideal robot: {robustness.describe()}")
        if kinds.active:
            stdout(f"disturbed by {kinds.describe()}; "
                   + (f"{summary['execution_replans']} execution replan(s), "
                      f"{len(summary['stopped'])} episode(s) ended as the goal became "
                      "unreachable" if watching else "open loop: no monitor"))


def _episodes(runs: list[dict], seed: int, gif: Optional[Path]) -> dict:
    """What both simulators' summaries say of their episodes one by one: the seeds that
    failed, each episode's collisions (by its seed), and the GIF written."""
    out = {"failed_seeds": [seed + k for k, r in enumerate(runs) if not r["success"]],
           "collisions": [{"seed": seed + k, **r["collisions"]} for k, r in enumerate(runs)
                          if any(r["collisions"].values())]}
    if gif:
        out["gif"] = str(gif)
    return out


def _simulate_rocobench(task: str, items: int, seed: int, episodes: int, as_json: bool,
                        gif: Optional[Path], rocobench: Optional[Path],
                        layout: Optional[str] = None, parallel: bool = False) -> None:
    """``simulate --sim rocobench``: the expert's episodes in RoCoBench's own scene."""
    import time

    from sgdt.sim.rocobench_expert import run_expert
    from sgdt.symbolic.problems import generate

    start = time.perf_counter()
    runs = []
    for k in range(episodes):
        options = family(task).take(items=items)
        if layout is not None:
            options["layout"] = layout
        spec = generate(task, seed=seed + k, **options)  # a grocery problem has no size
        episode = run_expert(spec, rocobench=rocobench, record=bool(gif) and k == 0,
                             parallel=parallel)
        if gif and k == 0:
            from sgdt.sim.gif import write_gif

            write_gif(gif, episode.frames)
        runs.append(episode.to_dict())
    summary = {"task": task, "items": len(spec.order),
               "episodes": episodes,
               "sim": "rocobench", "parallel": parallel,
               "success_rate": sum(r["success"] for r in runs) / episodes,
               "episodes_with_collisions": sum(bool(r["collisions"]) for r in runs),
               "mean_steps": sum(r["steps"] for r in runs) / episodes,
               "seconds": round(time.perf_counter() - start, 3), **_episodes(runs, seed, gif)}
    if as_json:
        stdout(json.dumps(summary))
    else:
        stdout(f"{task} on RoCoBench: {episodes} episode(s), success by RoCo's check "
               f"{summary['success_rate']:.0%}, {summary['episodes_with_collisions']} with a "
               f"collision, mean {summary['mean_steps']:.1f} steps"
               f"{' (arms at once)' if parallel else ''}, {summary['seconds']:.1f} s")


def collect(
    task: Family = task_argument(),
    items: int = typer.Option(6, help="Sandwich size: 5, 6 or 8."),
    episodes: int = typer.Option(..., help="Episodes to record."),
    seed: int = typer.Option(0, help="Seed of the first episode."),
    noise: float = typer.Option(0.01, help="Gaussian noise (m) on the expert's waypoints."),
    detour: float = typer.Option(0.3, help="Chance of a detour per subgoal."),
    hesitate: float = typer.Option(0.15, help="Chance of a shorter step (more steps)."),
    miss: float = typer.Option(0.3, help="Chance per subgoal that the landing step lands a few "
                               "cm off and is corrected (teaches recovery)."),
    out: Path = typer.Option(..., help="Minari datasets root to create."),
    workers: int = typer.Option(0, help="Processes or Ray CPUs (0: all cores)."),
    backend: str = backend_option(),
    address: Optional[str] = address_option(),
    # sgdt.sim.encoder.DEFAULT_OBS (a test keeps them equal; importing it would load numpy)
    obs: Obs = typer.Option(Obs.paper, help="The state recorded: paper (tools, every "
                            "object, flag: the paper's definition; the subgoal only in g) or "
                            "subgoal (tools, the subgoal's object and target, flag)."),
    keep_failed: bool = typer.Option(False, "--keep-failed", help="Keep the episodes that did "
                                     "not finish their plan (truncated; they collect less "
                                     "return) instead of dropping them: data of mixed "
                                     "quality. The metadata's kept_failed counts them."),
    parallel: bool = typer.Option(False, "--parallel", help="The expert carries out steps of "
                                  "different arms at once where the plan's schedule allows "
                                  "(cube sorting)."),
    sim: Sim = sim_option(),
    rocobench: Optional[Path] = rocobench_option(),
) -> None:
    """Record perturbed expert trajectories as a Minari dataset (on --sim rocobench: cube
    sorting and sandwich making so far)."""
    from sgdt.gcdt.dataset import collect as run

    if episodes < 1:
        raise SgdtError("--episodes must be at least 1")
    if parallel and task.value != "sort":
        raise SgdtError("--parallel runs cube sorting's plans (three arms); the two-arm tasks' "
                        "plans run one step at a time")
    where = backend_of(backend, workers or min(os.cpu_count() or 1, 2), address)
    with progress() as bar:
        job = bar.add_task("collecting", total=episodes)
        meta = run(task.value, family(task.value).items_of(items), episodes, seed, noise, out,
                   detour, hesitate, miss, progress=lambda: bar.advance(job), backend=where,
                   obs=obs.value, keep_failed=keep_failed, parallel=parallel, sim=sim.value,
                   rocobench=rocobench)
    stdout(json.dumps(meta))
