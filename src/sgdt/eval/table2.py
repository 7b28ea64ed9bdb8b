"""The GCDT evaluation (Table 2): the paper's metric, physical success and trajectory length
with 95 % confidence intervals, one column per checkpoint."""

from __future__ import annotations

import math
import statistics
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Optional

from sgdt.eval import paper
from sgdt.io import write_report_files
from sgdt.parallel import Backend, Folder, run_jobs
from sgdt.symbolic.splits import reserved, split_label


def mean_ci(values: list[float]) -> tuple[float, float]:
    """Mean and half-width of a normal 95 % interval."""
    m = statistics.fmean(values)
    if len(values) < 2:
        return m, float("nan")
    return m, 1.96 * statistics.stdev(values) / math.sqrt(len(values))


def wilson(successes: int, n: int) -> tuple[float, float, float]:
    """Rate and Wilson 95 % interval."""
    if n == 0:
        return 0.0, 0.0, 0.0
    z, p = 1.96, successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return p, max(0.0, centre - half), min(1.0, centre + half)


_worker: dict = {}


@dataclass(frozen=True)
class Column:
    """What every held-out episode of one checkpoint's column shares (the ``shared`` of
    :func:`gcdt_episode`'s jobs). The defaults are Table 2's: the rules' return-to-go with the
    paper's constants, no recipe change, 20 control steps per subgoal, no disturbance, open
    loop, one step at a time."""

    folder: Folder
    task: str
    items: int
    rtg_mode: str = "rules"
    change: int = 0
    unseen: bool = False
    h: int = 20
    robustness: Any = None
    """A :class:`sgdt.sim.noise.Robustness` (None: the ideal robot)."""
    rules: Optional[dict] = None
    """The return-to-go rules' constants (None: the paper's, InferenceReward's defaults)."""
    disturb: Any = None
    """A :class:`sgdt.sim.disturb.Disturb` (None: none)."""
    monitor: Any = None
    """A :class:`sgdt.monitor.watch.MonitorConfig`: the closed loop watches (None: open loop)."""
    layout: Optional[str] = None
    parallel: bool = False
    sim: str = "pybullet"
    """The simulator (:data:`sgdt.sim.backend.ENV_SIMS`)."""
    rocobench: Optional[str] = None
    """The RoCo checkout where ``sim`` is rocobench (resolved: every worker loads it)."""

    def env_key(self) -> tuple:
        """What the worker's cached env and model depend on."""
        return (self.folder.sha256, self.task, self.items, self.change, self.unseen, self.h,
                self.robustness, self.disturb, self.layout, self.parallel, self.sim,
                self.rocobench)


def gcdt_episode(column: Column, seed: int) -> dict:
    """One held-out episode (a job of :func:`sgdt.parallel.run_jobs`); the model and the env
    are built once per worker process and reused."""
    from sgdt.gcdt.rollout import InferenceReward, run_gcdt
    from sgdt.gcdt.train import load_model
    from sgdt.sim.env import CollabEnv

    c = column
    if _worker.get("key") != c.env_key():
        if "env" in _worker:
            _worker["env"].close()
        model = load_model(c.folder.local())
        _worker.update(key=c.env_key(), model=model,
                       env=CollabEnv(task=c.task, items=c.items, recipe=c.layout,
                                     change=c.change, unseen=c.unseen, h=c.h, obs=model.cfg.obs,
                                     robustness=c.robustness, disturb=c.disturb,
                                     parallel=c.parallel, sim=c.sim, rocobench=c.rocobench))
    watch = None
    if c.monitor is not None:  # the closed loop, replanning with Fast Downward
        from sgdt.monitor.watch import Watcher

        watch = Watcher(config=c.monitor, seed=seed)
    return run_gcdt(_worker["env"], _worker["model"], seed=seed, rtg_mode=c.rtg_mode,
                    reward=InferenceReward(**(c.rules or {})), watch=watch)


def close_worker() -> None:
    """Free this process's cached env (the in-process backend calls it at the end)."""
    if "env" in _worker:
        _worker.pop("env").close()
    _worker.clear()


def evaluate(checkpoints: list[str], task: str, items: int, episodes: int, seed: int,
             progress=None, workers: int = 1, backend=None, rtg: str = "rules",
             change: int = 0, unseen: bool = False, h: int | None = None, robustness=None,
             reward=None, disturb=None, monitor: bool = True, monitor_config=None,
             layout: str | None = None, parallel: bool = False, sim: str = "pybullet",
             rocobench: str | None = None) -> dict:
    """Run ``episodes`` held-out episodes per checkpoint (seeds seed..seed+E-1), each a job of
    ``backend`` (default: ``workers`` local processes); one torch thread per episode on every
    backend, so the figures do not depend on where the episodes ran. ``rtg``: what the
    return-to-go token carries (see :func:`sgdt.gcdt.rollout.run_gcdt`); ``change``: recipe
    items swapped for foods outside it, as ``sgdt problem --change`` does (with ``unseen``, for
    foods no training episode contains); ``h``: control steps per subgoal before an episode
    is cut short (default the simulator's: 20 in PyBullet, 60 on RoCoBench's scene);
    ``robustness``: the disturbances every episode meets (a
    :class:`sgdt.sim.noise.Robustness`; default none); ``reward``: the return-to-go rules'
    constants (a :class:`sgdt.gcdt.rollout.InferenceReward`; default the paper's). The report
    records both. ``disturb``: the named disturbances every episode meets (see
    :mod:`sgdt.sim.disturb`); ``monitor``: the closed loop watches each episode and replans
    from the perceived state with Fast Downward (this evaluates the GCDT; Table 1 evaluates
    the planner), as :class:`sgdt.monitor.watch.MonitorConfig` ``monitor_config`` says; False:
    open loop, the paper's setting. ``layout``: cube sorting's layout rule (``any``, ``roco``;
    default ``any``); ``parallel``: steps of different arms at once (:class:`CollabEnv`).
    ``sim``: the simulator, ``rocobench`` (RoCoBench's MuJoCo scene from the RoCo checkout
    ``rocobench``, else ``$SGDT_ROCOBENCH``; open loop, ``monitor=False``, undisturbed) or
    pybullet."""
    rtg = _rtg(rtg)
    from sgdt.gcdt.rollout import InferenceReward
    from sgdt.sim.noise import Robustness

    from sgdt.sim.disturb import Disturb

    from sgdt.sim.backend import env_sim

    robustness = robustness or Robustness()
    rules = (reward or InferenceReward()).constants()
    disturb = Disturb.parse(disturb)
    disturb.check_task(task)
    simulator = env_sim(sim)
    h = simulator.h if h is None else h
    simulator.check(task, disturb=disturb.active, robustness=robustness.active, gui=False,
                    parallel=parallel, monitor=monitor)  # refused before any worker starts
    rocobench = simulator.assets(rocobench)
    if monitor:
        from sgdt.monitor.watch import MonitorConfig

        monitor_config = monitor_config or MonitorConfig()
    from sgdt.symbolic.problems import generate

    if change:  # refuse an impossible change before any worker starts
        generate(task, items=items, change=change, seed=seed, unseen=unseen)
    if layout is not None:  # ... and a layout rule the family does not have
        generate(task, seed=seed, layout=layout)
    from sgdt.gcdt.rollout import check_arms
    from sgdt.gcdt.train import load_model
    from sgdt.sim.encoder import arm_names
    from sgdt.sim.env import collision_summary

    backend = backend or Backend(workers=workers)
    columns = []
    seeds = [seed + k for k in range(episodes)]
    for ck in checkpoints:
        model = load_model(ck)  # checks the checkpoint before any worker starts
        check_arms(model.cfg, task, len(arm_names(task)))
        folder = Folder.of(ck, with_files=backend.kind == "ray")
        try:
            column = Column(folder, task, items, rtg, change, unseen, h, robustness, rules,
                            disturb, monitor_config if monitor else None, layout, parallel,
                            sim, rocobench)
            runs = run_jobs(gcdt_episode, seeds, column, backend, progress)
        finally:
            close_worker()
        rate, rate_ci = mean_ci([100 * r["subgoal_rate"] for r in runs])
        wins = sum(r["success"] for r in runs)
        p, lo, hi = wilson(wins, episodes)
        length, length_ci = mean_ci([r["steps"] for r in runs])
        placed = sum(r["placement_success"] for r in runs)
        touching = sum(r["contact_success"] for r in runs)
        columns.append({"checkpoint": str(ck), "use_goals": model.cfg.use_goals,
                        "episodes": [_episode_row(seed + k, r) for k, r in enumerate(runs)],
                        "subgoal_rate": rate, "subgoal_rate_ci95": rate_ci,
                        "success_rate": 100 * p, "success_ci95": [100 * lo, 100 * hi],
                        "placement_success_rate": 100 * placed / episodes,
                        "contact_success_rate": 100 * touching / episodes,
                        "collisions_per_episode": collision_summary(runs)[
                            "collisions_per_episode"],
                        "episodes_with_collisions": sum(any(r["collisions"].values())
                                                        for r in runs),
                        "mean_steps": length, "mean_steps_ci95": length_ci,
                        **_closed_loop(runs),
                        "inference_ms_per_step": statistics.fmean(
                            r["inference_ms_per_step"] for r in runs)})
    return {"task": task, "items": items, **({"layout": layout} if layout else {}),
            **({"parallel": True} if parallel else {}),
            **({"sim": sim, "h": h} if sim != "pybullet" else {}),
            "episodes": episodes,
            "seeds": [seed, seed + episodes - 1], "split": split_label(seed),
            "content_disjoint": reserved(range(seed, seed + episodes)), "rtg": rtg,
            "change": change, "unseen": unseen, "robustness": robustness.to_dict(),
            "rtg_rules": rules, "disturb": disturb.to_dict(),
            "monitor": asdict(monitor_config) if monitor else None, "columns": columns,
            "paper": paper.TABLE2.get(str(items)) if task == "sandwich" and not change
            else None}


def _closed_loop(runs: list[dict]) -> dict:
    """What the disturbances did and what the monitor made of them, over a column's episodes."""
    watched = [r["monitor"] for r in runs if "monitor" in r]
    replans = [e for m in watched for e in m["events"] if e["kind"] == "replan"]
    seconds = sorted(e["seconds"] for e in replans if "seconds" in e)
    return {"disturbances_per_episode": statistics.fmean(len(r.get("disturbances", ()))
                                                         for r in runs),
            "execution_replans_per_episode": statistics.fmean(
                m["execution_replans"] for m in watched) if watched else None,
            "episodes_with_execution_replans": sum(m["execution_replans"] > 0
                                                   for m in watched),
            "stopped": sum(bool(r.get("stopped")) for r in runs),
            # episodes where a dropped item bounced off the still hand that lost it (no
            # collision: sgdt.sim.scene.Scene._clear_of_dropped)
            "episodes_with_drop_bounces": sum(bool(r.get("drop_bounce_substeps"))
                                              for r in runs),
            "median_replan_seconds": seconds[len(seconds) // 2] if seconds else None,
            "look_ms": statistics.fmean(m["look_ms"] for m in watched) if watched else None}


def _episode_row(seed: int, run: dict) -> dict:
    """What the report keeps of one episode: enough to compare two runs episode by episode."""
    monitor = run.get("monitor")
    return {"seed": seed, "success": bool(run["success"]),
            "disturbances": run.get("disturbances", []), "stopped": run.get("stopped"),
            "execution_replans": monitor["execution_replans"] if monitor else None,
            "monitor_events": monitor["events"] if monitor else None,
            "placement_success": bool(run["placement_success"]),
            "contact_success": bool(run["contact_success"]),
            "collisions": dict(run["collisions"]),
            "drop_bounce_substeps": int(run.get("drop_bounce_substeps", 0)),
            "subgoal_rate": float(run["subgoal_rate"]), "steps": int(run["steps"])}


def to_markdown(report: dict) -> str:
    head = f"# GCDT evaluation: {report['task']}, {report['items']} items"
    if report.get("layout"):
        head += f", {report['layout']} layouts"
    if report.get("parallel"):
        head += ", steps of different arms at once"
    if report.get("sim"):
        head += f", on the {report['sim']} scene (h {report['h']}, open loop)"
    if report.get("change"):
        head += f", {report['change']} changed" + (" (unseen foods)" if report.get("unseen")
                                                   else "")
    lines = [head, "", f"{report['episodes']} episodes, seeds {report['seeds'][0]}.."
             f"{report['seeds'][1]} (held out: training uses seeds below 10000). Task success rate "
             "(the paper's metric) = subgoals reached within 0.1 of the numeric subgoal / "
             "subgoals in the plan; physical success = the items placed (each sandwich item "
             "resting on the one before it, its centre over it; each grocery item in a bin slot "
             "of its own) and no arm in collision (with the other arm, a fixture or an item it "
             "does not hold); placement alone beside it, and RoCo's looser contact check (each "
             "sandwich item touching the one before it, each grocery item over the bin). "
             "95 % intervals.", "",
             "| checkpoint | subgoals | success rate (paper's metric) | physical success | "
             "placement alone | contact check | episodes with collisions | mean steps | "
             "execution replans (episodes) | ended: goal unreachable |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    if report["task"] == "sort":
        lines[2:2] = ["Cube sorting: physical success is every cube resting on its target "
                      "panel's square; RoCo's check, each touching it or within 10 cm of its "
                      "middle.", ""]
    mode = _rtg(report.get("rtg", "rules"))
    if mode != "rules":
        what = {"constant": "held at α·L (the rules never lower it)", "zero": "zeroed",
                "inverted": "inverted (α·L minus the rules' token: it starts at 0 and rises)"}
        lines[2:2] = [f"Ablation: the return-to-go token is {what[mode]}.", ""]
    measured = _conditions(report)[1]
    if measured:
        lines[2:2] = [measured, ""]
    theirs = report.get("paper")
    if theirs:
        lines.append(f"| paper, with subgoals | yes | {theirs['with']:.2f} % | - | - | - | - | "
                     f"{theirs['length']} | - | - |")
        lines.append(f"| paper, without subgoals | no | {theirs['without']:.2f} % | - | - | - | "
                     "- | - | - | - |")
    for c in report["columns"]:
        lo, hi = c["success_ci95"]
        touching = c.get("contact_success_rate")  # reports before the strict check: none
        lines.append(f"| `{c['checkpoint']}` | {'yes' if c['use_goals'] else 'no'} | "
                     f"{c['subgoal_rate']:.2f} ± {c['subgoal_rate_ci95']:.2f} % | "
                     f"{c['success_rate']:.1f} % [{lo:.1f}, {hi:.1f}] | "
                     f"{c.get('placement_success_rate', c['success_rate']):.1f} % | "
                     f"{'-' if touching is None else f'{touching:.1f} %'} | "
                     f"{c.get('episodes_with_collisions', '-')} | "
                     f"{c['mean_steps']:.1f} ± {c['mean_steps_ci95']:.1f} | "
                     + ("-" if c.get("execution_replans_per_episode") is None else
                        f"{c['execution_replans_per_episode']:.2f} per episode "
                        f"({c['episodes_with_execution_replans']})")
                     + f" | {c.get('stopped', '-')} |")
    return "\n".join(lines) + "\n"


def _conditions(report: dict) -> tuple[str, str]:
    """The disturbances and return-to-go constants a report was measured under, when they are
    not the defaults: as a file-name suffix and as a sentence ("", "" for the defaults)."""
    from sgdt.gcdt.rollout import InferenceReward
    from sgdt.sim.noise import Robustness

    noise = Robustness(**report.get("robustness", {}))
    rules = report.get("rtg_rules", InferenceReward().constants())
    short = {"pose_noise": "pose", "tracking_noise": "track", "latency": "latency",
             "randomize_physics": "physics"}
    suffix = "".join(f"-{short[k]}-{v:g}" for k, v in noise.to_dict().items() if v)
    sentence = f"Measured under {noise.describe()}." if noise.active else ""
    if rules != InferenceReward().constants():
        suffix += "".join(f"-{k}-{v:g}" for k, v in rules.items())
        sentence += (" " if sentence else "") + (
            f"Return-to-go rules with α = {rules['alpha']:g}, β = {rules['beta']:g}, "
            f"n = {rules['n']}.")
    kinds = (report.get("disturb") or {}).get("kinds") or []
    if kinds:
        suffix += "-disturb-" + "-".join(kinds)
        sentence += (" " if sentence else "") + f"Disturbed: {', '.join(kinds)} in every episode."
    if report.get("monitor") is None and "monitor" in report:
        suffix += "-open-loop"
        sentence += (" " if sentence else "") + "Open loop: no execution monitor."
    elif report.get("monitor"):
        sentence += (" " if sentence else "") + (
            "Closed loop: the execution monitor replans from the perceived state with Fast "
            "Downward.")
    return suffix, sentence


def _rtg(name: str) -> str:
    from sgdt.gcdt.rollout import rtg_mode_of  # imported here: the rollout loads numpy

    return rtg_mode_of(name)


def write(report: dict, out: Path) -> tuple[Path, Path]:
    mode = _rtg(report.get("rtg", "rules"))
    name = f"gcdt-{report['task']}-{report['items']}" + ("" if mode == "rules" else f"-rtg-{mode}")
    if report.get("change"):
        name += f"-change-{report['change']}" + ("-unseen" if report.get("unseen") else "")
    name += _conditions(report)[0]
    return write_report_files(out, name, report,
                              to_markdown(report))
