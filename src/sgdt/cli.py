"""The ``sgdt`` command line. Each command imports what it needs when it runs, so
``sgdt --help`` and ``sgdt validate`` never pay for torch, pybullet or llama.cpp."""

from __future__ import annotations

import errno
import json
import os
import sys
from enum import Enum
from pathlib import Path
from typing import List, Optional

import typer

from sgdt.errors import EXIT_INVALID, EXIT_OK, EXIT_RESOURCE, SgdtError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="sgdt: a symbolically-guided decision transformer for two-arm tasks.")


class Task(str, Enum):
    sandwich = "sandwich"
    grocery = "grocery"


class Rtg(str, Enum):
    paper = "paper"
    constant = "constant"
    zero = "zero"


class Obs(str, Enum):
    paper = "paper"
    subgoal = "subgoal"


class Format(str, Enum):
    verbs = "verbs"
    pddl = "pddl"


def _out(text: str) -> None:
    sys.stdout.write(text if text.endswith("\n") else text + "\n")


def _err(text: str) -> None:
    sys.stderr.write(f"sgdt: {text}\n")


def _progress(*columns, log: bool = True, **options):
    """rich's progress bar, on stderr (stdout keeps the command's output, JSON included). In a
    log (a batch job, a pipe), where no bar is drawn, a plain line per tenth of the work: the
    task's description, done/total and its numeric fields (``log=False``: the caller writes
    its own with ``line``)."""
    from rich.console import Console
    from rich.progress import Progress

    class LogProgress(Progress):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.logged: dict = {}  # task id -> the completed count last written

        def line(self, text: str) -> None:
            """``text`` as a line of the log; nothing on a terminal, where the bar shows."""
            if not self.console.is_terminal:
                self.console.print(text, soft_wrap=True, highlight=False)

        def _log(self, task_id) -> None:
            if not log or self.console.is_terminal:
                return
            task = self._tasks[task_id]
            done, total = int(task.completed), int(task.total or 0)
            every = max(1, total // 10)
            last = self.logged.get(task_id)
            if last == done or (last is not None and done // every == last // every
                                and done != total):
                return
            self.logged[task_id] = done
            extra = "".join(f" {k} {v:.4g}" for k, v in task.fields.items()
                            if isinstance(v, float))
            self.console.print(f"{task.description}: {done}/{total}{extra}", soft_wrap=True,
                               highlight=False)

        def advance(self, task_id, advance: float = 1) -> None:
            super().advance(task_id, advance)
            self._log(task_id)

        def update(self, task_id, **kwargs) -> None:
            super().update(task_id, **kwargs)
            self._log(task_id)

    console = Console(stderr=True)
    # no terminal: no bar at all (rich would still print its last frame when it stops)
    return LogProgress(*columns, console=console, disable=not console.is_terminal, **options)


BACKEND_HELP = ("local: this process or --workers local processes; ray: one Ray task per job "
                "(a local Ray instance with --workers CPUs, or the cluster at --address).")
ADDRESS_HELP = "Ray cluster to use (HOST:PORT of 'ray start --head', or 'auto')."


def _backend(kind: str, workers: int, address: Optional[str]):
    """The Backend of the --backend, --workers (0: all cores) and --address options."""
    from sgdt.parallel import Backend

    if workers < 0:
        raise SgdtError("--workers must be 0 (all cores) or more")
    return Backend(kind=kind.lower(), workers=workers or os.cpu_count() or 1, address=address)


@app.command()
def problem(
    task: Task = typer.Argument(..., help="sandwich or grocery"),
    items: int = typer.Option(6, "--items", help="Recipe length for sandwich: 5, 6 or 8."),
    recipe: Optional[str] = typer.Option(None, help="bacon, vegetarian, beef_patty, ham, full."),
    change: int = typer.Option(0, help="Replace this many middle items with foods not in the "
                                       "recipe (0-3)."),
    unseen: bool = typer.Option(False, help="Draw the replacements from foods no training "
                                "episode contains (lettuce, onion rings, fried egg, avocado)."),
    seed: int = typer.Option(0, help="Seed for the layout and the shuffle."),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="Write here, not stdout."),
) -> None:
    """Generate a PDDL problem for a sandwich or grocery episode."""
    from sgdt.symbolic.problems import generate

    kwargs = {"seed": seed}
    if unseen and not change:
        raise SgdtError("--unseen needs --change K: the number of items to swap")
    if task == Task.sandwich:
        kwargs.update(items=items, recipe=recipe, change=change, unseen=unseen)
    elif unseen or change:
        raise SgdtError("--change and --unseen swap sandwich recipe items; grocery has no recipe")
    text = generate(task.value, **kwargs).to_pddl()
    if output:
        from sgdt.io import atomic_write_text

        atomic_write_text(output, text)
    else:
        _out(text)


@app.command()
def validate(
    domain: str = typer.Argument(..., help="PDDL domain file ('-' for stdin)."),
    problem: str = typer.Argument(..., help="PDDL problem file ('-' for stdin)."),
    plan: str = typer.Argument(..., help="Plan file, IPC '(a x y)' or verb 'A x y' lines "
                                         "('-' for stdin)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    optimal: bool = typer.Option(False, "--optimal", help="Also compare with Fast Downward's "
                                                          "optimal length."),
    timeout: float = typer.Option(60.0, help="Seconds for the optimal planner."),
) -> None:
    """Validate a plan. Exit 0 valid, 1 invalid, 2 unreadable input."""
    from sgdt.symbolic.pddl import load_task, read_text
    from sgdt.symbolic.validate import validate as run

    if [domain, problem, plan].count("-") > 1:
        raise SgdtError("only one of DOMAIN, PROBLEM, PLAN can be '-' (standard input)")
    task = load_task(domain, problem)
    plan_text, plan_src = read_text(plan if plan == "-" else Path(plan), "plan")
    verdict = run(task, plan_text, plan_src)
    if optimal:
        from sgdt.symbolic.solve import optimal_length

        verdict.optimal_length = optimal_length(task, timeout)
        verdict.optimal = verdict.valid and verdict.plan_length == verdict.optimal_length
    _out(json.dumps(verdict.to_dict()) if as_json else verdict.explain())
    raise typer.Exit(EXIT_OK if verdict.valid else EXIT_INVALID)


class Planner(str, Enum):
    fd = "fast-downward"
    fd_opt = "fast-downward-opt"
    llm = "llm"


class Decoding(str, Enum):
    free = "free"
    grammar = "grammar"
    state = "state"


@app.command()
def plan(
    domain: str = typer.Argument(..., help="PDDL domain file."),
    problem: str = typer.Argument(..., help="PDDL problem file."),
    planner: Planner = typer.Option(Planner.fd_opt, help="fast-downward, fast-downward-opt or "
                                                         "llm."),
    timeout: float = typer.Option(60.0, help="Seconds for Fast Downward."),
    fmt: Format = typer.Option(Format.verbs, "--format", help="verbs or pddl."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    decoding: Decoding = typer.Option(Decoding.free, help="LLM decoding: free, grammar, state."),
    model: Optional[str] = typer.Option(None, help="GGUF file (default: $SGDT_MODEL or the "
                                                   "embedded Gemma 3 270M)."),
    adapter: Optional[str] = typer.Option(None, help="LoRA adapter GGUF (or folder) for the LLM; "
                                                     "default: the shipped one on the embedded "
                                                     "model; 'none' for the base model."),
    guidance: Optional[str] = typer.Option(None, help="Operator guidance added to the task "
                                                      "context."),
    max_replans: int = typer.Option(5, help="Replans after the first LLM attempt."),
    interactive: bool = typer.Option(False, help="Ask the operator for guidance after each "
                                                 "failed attempt."),
    seed: int = typer.Option(0, help="LLM sampling seed."),
) -> None:
    """Plan a problem with Fast Downward or the LLM planner. Exit 0 solved, 3 unsolvable,
    4 timed out, 5 unsupported."""
    from sgdt.symbolic.pddl import load_task

    task = load_task(domain, problem)
    if planner == Planner.llm:
        from sgdt.planner.loop import PlannerConfig, plan_with_llm

        config = PlannerConfig(decoding=decoding.value, model=model, max_replans=max_replans,
                               seed=seed, timeout=timeout, adapter=adapter)
        ask = _ask_operator if interactive else None
        result = plan_with_llm(task, config, guidance=guidance, ask_guidance=ask)
        if as_json:
            _out(json.dumps(result.to_dict()))
        else:
            _out(result.plan.text(fmt.value))
            _err(result.summary())
        return
    from sgdt.symbolic.solve import solve

    solution = solve(task, planner.value, timeout)
    if as_json:
        _out(json.dumps({"plan": solution.plan.verbs(), "length": solution.length,
                         "optimal": solution.optimal, "status": solution.status,
                         "planner": solution.planner, "seconds": round(solution.seconds, 3)}))
    else:
        _out(solution.plan.text(fmt.value))


@app.command()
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
    _out(f"recipe    {' -> '.join(problem.spec.order)}")
    result = plan_and_execute(problem, planner=planner, render=True, seed=0)
    verdict = validate_steps(problem.pddl, result.plan)
    write_gif(gif, result.frames)
    _print_result(result, False, gif)
    _out(f"verdict   {verdict.explain().splitlines()[0]}; optimal length "
         f"{result.optimal_length}")
    raise typer.Exit(EXIT_OK if result.success and verdict.valid else EXIT_INVALID)


@app.command("evaluate-planner")
def evaluate_planner(
    tasks: str = typer.Option("sandwich-5,sandwich-6,sandwich-8,grocery",
                              help="Comma-separated: sandwich-5, sandwich-6, sandwich-8, grocery."),
    problems: int = typer.Option(10, help="Problems per task."),
    seed: int = typer.Option(1000, help="First problem seed (seeds seed..seed+N-1)."),
    decoding: str = typer.Option("free,grammar,state", help="Comma-separated decoding modes."),
    model: Optional[str] = typer.Option(None, help="GGUF file (default: embedded model)."),
    adapter: Optional[str] = typer.Option(None, help="LoRA adapter GGUF (or folder) for the LLM; "
                                                     "default: the shipped one on the embedded "
                                                     "model; 'none' for the base model."),
    max_replans: int = typer.Option(5, help="Replans after the first attempt."),
    out: Path = typer.Option(Path("runs/planner"), help="Folder for the report files."),
    append: bool = typer.Option(False, help="Add these rows to the report already in --out "
                                            "(rows of the same task, decoding and adapter are "
                                            "replaced)."),
    workers: int = typer.Option(1, help="Processes or Ray CPUs (0: all cores); with more than "
                                "one, each worker's llama.cpp runs one thread."),
    backend: str = typer.Option("local", help=BACKEND_HELP),
    address: Optional[str] = typer.Option(None, help=ADDRESS_HELP),
) -> None:
    """Table 1: accuracy, replans, fallback rate and speed of the LLM planner per task."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, \
        TimeElapsedColumn

    from sgdt.planner.loop import DECODINGS
    from sgdt.eval.table1 import TASKS, evaluate_planner as run, write_report

    task_list = [t.strip() for t in tasks.split(",") if t.strip()]
    modes = [d.strip() for d in decoding.split(",") if d.strip()]
    for name in task_list:
        if name not in TASKS:
            raise SgdtError(f"unknown task {name!r}; choose from {', '.join(TASKS)}")
    for mode in modes:
        if mode not in DECODINGS:
            raise SgdtError(f"unknown decoding {mode!r}; choose from {', '.join(DECODINGS)}")
    if problems < 1:
        raise SgdtError("--problems must be at least 1")
    where = _backend(backend, workers, address)
    total = len(task_list) * len(modes) * problems * max(1, len(
        [a for a in (adapter or "default").split(",") if a.strip()]))
    with _progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), transient=False) as bar:
        job = bar.add_task("planning", total=total)

        def step(message: str) -> None:
            bar.update(job, advance=1, description=message[:60])

        report = run(task_list, problems, seed, modes, model, max_replans, progress=step,
                     adapter=adapter, backend=where)
    js, md = write_report(report, out, append=append)
    _out(f"wrote {js} and {md}")


@app.command("distill-planner")
def distill_planner(
    out: Path = typer.Option(..., "--out", help="Folder for adapter.gguf, training.json and the "
                                                "checkpoint."),
    tasks: str = typer.Option("sandwich-5,sandwich-6,grocery",
                              help="Comma-separated problem families to train on."),
    problems: int = typer.Option(1200, help="Training problems (seeds seed..seed+N-1, < 10000)."),
    seed: int = typer.Option(0, help="First training seed."),
    steps: int = typer.Option(1200, help="Optimiser steps, one problem each."),
    rank: int = typer.Option(16, help="LoRA rank."),
    alpha: float = typer.Option(32.0, help="LoRA alpha."),
    lr: float = typer.Option(3e-4, help="Peak learning rate."),
    changed_share: float = typer.Option(0.5, help="Share of sandwiches with 1-3 changed items."),
    guided_share: float = typer.Option(0.3, help="Share of grocery problems with slot guidance."),
    targets: str = typer.Option("canonical", help="canonical or fd (see the README)."),
    model: Optional[str] = typer.Option(None, help="Base GGUF (default: the embedded model)."),
    checkpoint_every: int = typer.Option(100, help="Steps between checkpoints."),
    init: Optional[Path] = typer.Option(None, help="Start from the LoRA of an earlier --out "
                                                   "folder (fine-tuning)."),
    warmup: int = typer.Option(30, help="Warm-up steps."),
    resume: bool = typer.Option(False, help="Continue the checkpoint in --out."),
) -> None:
    """Distil Fast Downward's optimal plans into a LoRA adapter (GGUF) for the LLM planner."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, \
        TimeElapsedColumn, TimeRemainingColumn

    from sgdt.planner.distill import DistillConfig, distill

    cfg = DistillConfig(tasks=tuple(t.strip() for t in tasks.split(",") if t.strip()),
                        problems=problems, seed=seed, steps=steps, rank=rank, alpha=alpha, lr=lr,
                        changed_share=changed_share, guided_share=guided_share, targets=targets,
                        model=model, checkpoint_every=checkpoint_every, warmup=warmup,
                        init=str(init) if init else None)
    with _progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), TimeRemainingColumn(), transient=False) as bar:
        jobs: dict[str, int] = {}

        def show(phase: str, done: int, total: int, info: dict) -> None:
            if phase not in jobs:
                jobs[phase] = bar.add_task(phase, total=total)
            text = f"{phase} loss {info['loss']:.4f}" if "loss" in info else phase
            bar.update(jobs[phase], completed=done, description=text)

        result = distill(cfg, out, resume=resume, progress=show,
                         command="sgdt " + " ".join(sys.argv[1:]))
    _out(f"wrote {result.adapter} ({result.steps} steps, final loss "
         f"{sum(result.losses[-20:]) / max(1, len(result.losses[-20:])):.4f}, "
         f"{result.seconds:.0f} s)")


@app.command("check-reach")
def check_reach(
    problem: str = typer.Argument(..., help="A generated PDDL problem (carries its layout)."),
    plan: str = typer.Argument(..., help="Plan file ('-' for stdin)."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
) -> None:
    """Check that every subgoal of a plan is reachable (workspace and Pinocchio IK).
    Exit 0 all reachable, 1 some unreachable, 2 unreadable input."""
    from sgdt.sim.reach import check_reach as run, to_dicts
    from sgdt.symbolic.pddl import read_text
    from sgdt.symbolic.plan import parse_plan
    from sgdt.symbolic.problem import Problem, spec_from_layout

    loaded = Problem.load(problem)
    # the reachability of a scene that a problem without its layout does not pin down is moot
    spec = spec_from_layout(loaded.pddl.problem_text, loaded.pddl.problem_source)
    plan_text, plan_src = read_text(plan if plan == "-" else Path(plan), "plan")
    steps = parse_plan(plan_text, loaded.pddl, plan_src)
    problems = run(spec, steps)
    if as_json:
        _out(json.dumps({"reachable": not problems, "subgoals": len(steps),
                         "unreachable": to_dicts(problems)}))
    else:
        _out(f"all {len(steps)} subgoals reachable" if not problems else
             "\n".join(["UNREACHABLE:"] + [f"  - {p.sentence()}" for p in problems]))
    raise typer.Exit(EXIT_OK if not problems else EXIT_INVALID)


@app.command()
def simulate(
    task: Task = typer.Argument(..., help="sandwich or grocery"),
    items: int = typer.Option(6, help="Sandwich size: 5, 6 or 8."),
    seed: int = typer.Option(0, help="Seed of the first episode (then seed+1, ...)."),
    episodes: int = typer.Option(1, help="Number of episodes."),
    expert: bool = typer.Option(True, "--expert/--no-expert", help="Run the scripted expert."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    gif: Optional[Path] = typer.Option(None, help="Write the first episode as a GIF."),
) -> None:
    """Run the scripted expert in the PyBullet simulator and report success."""
    import statistics
    import time

    from sgdt.sim.env import CollabEnv, collision_summary
    from sgdt.sim.expert import run_episode

    if not expert:
        raise SgdtError("only --expert is available here; run a trained model with 'sgdt run' "
                        "or 'sgdt evaluate'")
    if episodes < 1:
        raise SgdtError("--episodes must be at least 1")
    start = time.perf_counter()
    env = CollabEnv(task=task.value, items=items, render_mode="rgb_array" if gif else None)
    runs = []
    for k in range(episodes):
        report = run_episode(env, seed=seed + k, record=bool(gif) and k == 0)
        if gif and k == 0:
            from sgdt.sim.gif import write_gif

            write_gif(gif, report["frames"])
        report.pop("frames", None)
        runs.append(report)
    env.close()
    summary = {"task": task.value, "items": items if task == Task.sandwich else 6,
               "episodes": episodes,
               "success_rate": sum(r["success"] for r in runs) / episodes,
               **collision_summary(runs),
               "subgoal_rate": statistics.fmean(r["subgoal_rate"] for r in runs),
               "mean_steps": statistics.fmean(r["steps"] for r in runs),
               "seconds": round(time.perf_counter() - start, 3),
               "failed_seeds": [seed + k for k, r in enumerate(runs) if not r["success"]],
               "collisions": [{"seed": seed + k, **r["collisions"]} for k, r in enumerate(runs)
                              if any(r["collisions"].values())]}
    if gif:
        summary["gif"] = str(gif)
    if as_json:
        _out(json.dumps(summary))
    else:
        _out(f"{task.value}: {episodes} episode(s), physical success {summary['success_rate']:.0%}"
             f" (placement alone {summary['placement_success_rate']:.0%}; "
             f"{_collisions_text(summary['collisions_per_episode'])}), subgoals reached "
             f"{summary['subgoal_rate']:.1%}, mean {summary['mean_steps']:.1f} steps, "
             f"{summary['seconds']:.1f} s")


def _collisions_text(per_kind: dict) -> str:
    if not any(per_kind.values()):
        return "no collisions"
    return "collisions per episode: " + ", ".join(f"{k} {v:g}" for k, v in per_kind.items())


@app.command()
def collect(
    task: Task = typer.Argument(..., help="sandwich or grocery"),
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
    backend: str = typer.Option("local", help=BACKEND_HELP),
    address: Optional[str] = typer.Option(None, help=ADDRESS_HELP),
    # sgdt.sim.encoder.DEFAULT_OBS (a test keeps them equal; importing it would load numpy)
    obs: Obs = typer.Option(Obs.paper, help="The state recorded: paper (tools, every "
                            "object, flag: the paper's definition; the subgoal only in g) or "
                            "subgoal (tools, the subgoal's object and target, flag)."),
) -> None:
    """Record perturbed expert trajectories as a Minari dataset."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, \
        TimeElapsedColumn

    from sgdt.gcdt.dataset import collect as run

    if episodes < 1:
        raise SgdtError("--episodes must be at least 1")
    where = _backend(backend, workers or min(os.cpu_count() or 1, 2), address)
    with _progress(TextColumn("collecting"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn()) as bar:
        job = bar.add_task("collecting", total=episodes)
        meta = run(task.value, items if task == Task.sandwich else 6, episodes, seed, noise, out,
                   detour, hesitate, miss, progress=lambda: bar.advance(job), backend=where,
                   obs=obs.value)
    _out(json.dumps(meta))


@app.command()
def train(
    data: List[Path] = typer.Argument(..., help="Dataset folders written by 'sgdt collect'."),
    out: Path = typer.Option(..., help="Checkpoint folder."),
    steps: int = typer.Option(3000, help="Optimizer steps in total."),
    batch_size: int = typer.Option(64, help="Windows per step."),
    lr: float = typer.Option(6e-4, help="Peak learning rate."),
    seed: int = typer.Option(0, help="Seed."),
    no_subgoals: bool = typer.Option(False, "--no-subgoals", help="The ablation without "
                                                                  "subgoal tokens."),
    resume: bool = typer.Option(False, help="Continue the run in --out."),
    init: Optional[Path] = typer.Option(None, help="Fine-tune from this checkpoint."),
    context: Optional[int] = typer.Option(None, help="Context length K (default 8; with --init, "
                                          "the checkpoint's)."),
    checkpoint_every: int = typer.Option(500, help="Steps between checkpoints."),
) -> None:
    """Train the GCDT (Algorithm 1); safetensors checkpoints, resumable."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, \
        TimeElapsedColumn

    from sgdt.gcdt.model import GCDTConfig
    from sgdt.gcdt.train import TrainConfig, train as run

    if checkpoint_every < 1:
        raise SgdtError("--checkpoint-every must be at least 1")
    cfg = TrainConfig(steps=steps, batch_size=batch_size, lr=lr, seed=seed,
                      checkpoint_every=checkpoint_every)
    # with --init the checkpoint's architecture rules; only flags given explicitly are checked
    model_cfg = None if init and not no_subgoals and context is None else GCDTConfig(
        use_goals=not no_subgoals, context=context or 8)
    with _progress(TextColumn("training"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("loss {task.fields[loss]:.5f}"), TimeElapsedColumn()) as bar:
        job = bar.add_task("training", total=steps, loss=float("nan"))
        record = run([str(d) for d in data], out, cfg, model_cfg, str(init) if init else None,
                     resume, progress=lambda k, loss: bar.update(job, completed=k, loss=loss))
    _out(f"trained {record['step']} steps in {record['seconds']:.1f} s, final loss "
         f"{record['final_loss']:.5f}; checkpoint in {out}")


@app.command()
def evaluate(
    task: Task = typer.Argument(..., help="sandwich or grocery"),
    checkpoint: List[Path] = typer.Option(..., help="Checkpoint folder (repeat to compare)."),
    items: int = typer.Option(5, help="Sandwich size."),
    episodes: int = typer.Option(100, help="Episodes per checkpoint."),
    seed: int = typer.Option(10000, help="First seed (held out: training uses lower seeds)."),
    out: Path = typer.Option(Path("runs/eval"), help="Folder for the report."),
    workers: int = typer.Option(1, help="Processes or Ray CPUs (0: all cores). Every episode "
                                "runs with one torch thread, so the figures do not depend on "
                                "the backend or the number of workers."),
    backend: str = typer.Option("local", help=BACKEND_HELP),
    address: Optional[str] = typer.Option(None, help=ADDRESS_HELP),
    rtg: Rtg = typer.Option(Rtg.paper, help="What the return-to-go token carries: paper (lowered "
                            "by the inference-stage rules), constant (never lowered) or zero (an "
                            "ablation)."),
    change: int = typer.Option(0, help="Swap this many recipe items for foods outside the "
                               "recipe (as `sgdt problem --change`; sandwiches only)."),
    unseen: bool = typer.Option(False, help="With --change: swap in foods no training episode "
                                "contains."),
) -> None:
    """Table 2: the paper's metric, physical success, trajectory length, 95 % intervals."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, \
        TimeElapsedColumn

    from sgdt.eval.table2 import evaluate as run, to_markdown, write

    n_items = items if task == Task.sandwich else 6
    if episodes < 1:
        raise SgdtError("--episodes must be at least 1")
    if (change or unseen) and task != Task.sandwich:
        raise SgdtError("--change and --unseen swap sandwich recipe items; grocery has no recipe")
    if unseen and not change:
        raise SgdtError("--unseen needs --change K: the number of items to swap")
    where = _backend(backend, workers, address)
    with _progress(TextColumn("evaluating"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn()) as bar:
        job = bar.add_task("evaluating", total=episodes * len(checkpoint))
        report = run([str(c) for c in checkpoint], task.value, n_items, episodes, seed,
                     progress=lambda: bar.advance(job), backend=where, rtg=rtg.value,
                     change=change, unseen=unseen)
    js, md = write(report, out)
    _out(to_markdown(report))
    _out(f"wrote {js} and {md}")


@app.command()
def reproduce(
    profile: str = typer.Option("smoke", help="smoke: every path on tiny sizes (minutes; the "
                                "numbers mean nothing); paper: the shipped recipes and 100 "
                                "held-out episodes per cell (hours)."),
    only: Optional[str] = typer.Option(None, help="Comma-separated studies: table1, table2, "
                                       "zero_shot, changed_items, cross_task (default: all)."),
    out: Path = typer.Option(Path("runs/reproduce"), help="Folder for report.md, report.json, "
                             "cross-task.png and the work it resumes from."),
    workers: int = typer.Option(2, help="Processes or Ray CPUs for data and evaluation "
                                "(0: all cores)."),
    backend: str = typer.Option("local", help=BACKEND_HELP),
    address: Optional[str] = typer.Option(None, help=ADDRESS_HELP),
    readme: Optional[Path] = typer.Option(None, help="Then rewrite this README's generated "
                                          "results section from report.json."),
) -> None:
    """Every table and figure of the paper, ours beside the paper's; a rerun resumes."""
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn

    from sgdt.eval.reproduce import plan_jobs, reproduce as run_all

    studies = [s.strip() for s in only.split(",") if s.strip()] if only else None
    where = _backend(backend, workers, address)
    total = plan_jobs(profile, studies) if profile in ("smoke", "paper") else 1.0
    done = {"estimate": 0.0, "estimated": 0.0, "actual": 0.0}
    with _progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                   TextColumn("{task.fields[left]}"), log=False) as bar:
        job_bar = bar.add_task("reproducing", total=total, left="")

        def progress(job, seconds):
            done["estimate"] += job.estimate
            if seconds is not None:  # run now, not read back from an earlier run
                done["estimated"] += job.estimate
                done["actual"] += seconds
            pace = done["actual"] / done["estimated"] if done["estimated"] else 1.0
            left = max(0.0, total - done["estimate"]) * pace
            bar.update(job_bar, completed=min(total, done["estimate"]),
                       description=f"{job.key[:48]:<48}", left=f"~{left / 60:.0f} min left")
            how = "done before" if seconds is None else f"took {seconds:.0f} s"
            bar.line(f"{job.key}: {how}; ~{left / 60:.0f} min left")  # one per job in a log

        report = run_all(out, profile, studies, where, progress)
    if readme is not None:
        from sgdt.eval.reproduce import update_readme

        figure = os.path.relpath(out / "cross-task.png", readme.resolve().parent)
        update_readme(readme, report, figure)
        _out(f"rewrote the generated results section of {readme}")
    _out(f"wrote {out / 'report.md'}, {out / 'report.json'}"
         + (f" and {out / 'cross-task.png'}" if "cross_task" in report else "")
         + f" ({report['seconds']:.0f} s)")


@app.command()
def run(
    problem: str = typer.Argument(..., help="PDDL problem file ('-' for stdin)."),
    domain: Optional[str] = typer.Option(None, help="PDDL domain (default: the shipped domain "
                                                    "named by the problem)."),
    planner: str = typer.Option("llm", help="llm or fast-downward-opt."),
    decoding: Decoding = typer.Option(Decoding.free, help="LLM decoding: free, grammar, state."),
    model: Optional[str] = typer.Option(None, help="GGUF file for the LLM planner."),
    adapter: Optional[str] = typer.Option(None, help="LoRA adapter GGUF (or folder) for the LLM; "
                                                     "default: the shipped one on the embedded "
                                                     "model; 'none' for the base model."),
    guidance: Optional[str] = typer.Option(None, help="Operator guidance for the planner."),
    checkpoint: Optional[Path] = typer.Option(None, help="GCDT checkpoint (default: the shipped "
                                              "one for the problem's task)."),
    seed: int = typer.Option(0, help="Seed."),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object."),
    gif: Optional[Path] = typer.Option(None, help="Write the episode as a GIF."),
) -> None:
    """Plan and execute: LLM plan (validated, replanned, FD fallback), reachability, GCDT."""
    from sgdt.symbolic.pddl import read_text
    from sgdt.pipeline import plan_and_execute

    text, _ = read_text(problem, "problem") if problem == "-" else (problem, problem)
    result = plan_and_execute(text, model=model, adapter=adapter, checkpoint=checkpoint,
                              guidance=guidance,
                              decoding=decoding.value, planner=planner, domain=domain,
                              render=gif is not None, seed=seed)
    if gif:
        from sgdt.sim.gif import write_gif

        write_gif(gif, result.frames)
    _print_result(result, as_json, gif)
    raise typer.Exit(EXIT_OK if result.success else EXIT_INVALID)


def _print_result(result, as_json: bool, gif) -> None:
    if as_json:
        data = result.to_dict()
        if gif:
            data["gif"] = str(gif)
        _out(json.dumps(data))
        return
    _out(f"problem   {result.problem}")
    how = ""
    if result.planner.get("decoding"):
        adapter = result.planner.get("adapter")
        how = (f" ({result.planner['decoding']} decoding"
               f"{', adapter ' + Path(adapter).parent.name if adapter else ', no adapter'})")
    _out(f"plan      {len(result.plan)} subgoals from {result.source}{how}, {result.replans} "
         f"replan(s), {result.timings['plan_seconds']:.1f} s")
    for k, (line, o) in enumerate(zip(result.plan.verbs(), result.outcomes), 1):
        mark = "reached" if o["reached"] else "missed"
        _out(f"  {k:>2}. {line:<36} {mark}{'' if o['step'] is None else ' at step ' + str(o['step'])}")
    _out(f"execute   {result.steps} steps with {result.checkpoint}, "
         f"{result.timings['execute_seconds']:.1f} s, "
         f"{result.timings['inference_ms_per_step']:.2f} ms per GCDT step")
    _out(f"result    subgoals reached {result.subgoal_rate:.0%} (paper's metric), physical "
         f"success: {'yes' if result.success else 'no'} (placement "
         f"{'right' if result.placement_success else 'wrong'}, "
         f"{_collisions_text(result.collisions)})")
    if gif:
        _out(f"gif       {gif}")


def _ask_operator(attempt: int, reason: str) -> str | None:
    _err(f"attempt {attempt} failed: {reason}")
    try:
        return input("guidance for the next attempt (empty to keep going): ").strip() or None
    except EOFError:
        return None


def main(argv: List[str] | None = None) -> int:
    """Entry point: run the app, turn every error into one line and an exit status."""
    try:
        code = app(args=argv, prog_name="sgdt", standalone_mode=False)
        return code if isinstance(code, int) else EXIT_OK
    except typer.Exit as stop:
        return stop.exit_code
    except SgdtError as exc:
        _err(str(exc))
        return exc.exit_code
    except KeyboardInterrupt:
        _err("interrupted")
        return 130
    except OSError as exc:  # a full disk, a read-only folder, a vanished file
        if os.environ.get("SGDT_DEBUG"):
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        what = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "disk quota exceeded",
                errno.EFBIG: "file too large for this file system"}.get(exc.errno)
        kept = " (nothing half-written was kept)" if what else ""
        _err(f"{where}{what or exc.strerror or exc}{kept}")
        return EXIT_RESOURCE
    except typer.Abort:
        return 130
    except Exception as exc:  # click's usage errors (typer vendors click) and the unexpected
        if hasattr(exc, "show") and isinstance(getattr(exc, "exit_code", None), int):
            exc.show()
            return exc.exit_code
        if os.environ.get("SGDT_DEBUG"):
            raise
        _err(f"internal error: {type(exc).__name__}: {exc} (set SGDT_DEBUG=1 for details)")
        return 70


if __name__ == "__main__":
    sys.exit(main())
