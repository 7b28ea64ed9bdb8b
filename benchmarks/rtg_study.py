"""Does the return-to-go settle anything when the data are of mixed quality? A GCDT trained on
expert, perturbed and failing sandwich episodes, evaluated with the return-to-go token as the
paper's inference-stage rules set it and three wrong ones (held at α·L, zeroed, inverted).

    .venv/bin/python benchmarks/rtg_study.py [--expert 150] [--perturbed 150] [--failing 150]
        [--steps 6000] [--episodes 100] [--workers 1] [--out DIR]

Stages, each written under DIR (default benchmarks/results/gcdt/rtg-study) and skipped when its
output is there, so a rerun resumes where the last one stopped:

  data/expert, data/perturbed, data/failing  the three datasets (sgdt collect), sandwich with
                                             --items on training seeds: the shipped recipe's
                                             perturbations; much larger ones; the largest, with
                                             the failed episodes kept (--keep-failed)
  checkpoint/                                a GCDT trained on all three (sgdt train, the
                                             default config; a cut-short run resumes)
  eval/<mode>.json                           table2.evaluate on validation seeds, per mode
  rtg-study.json, rtg-study.md               the report: the data's composition, success with
                                             its Wilson 95 % interval and mean steps per mode,
                                             and each mode against the rules, episode by episode

A stage whose output was made with other settings (sizes, steps, another checkpoint) is not
reused: the data and the checkpoint are refused with a message, an evaluation is run again.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks/results/gcdt/rtg-study"
MODES = ("rules", "constant", "zero", "inverted")
# quality: (perturbation of sgdt.sim.expert.Expert, keep the failed episodes, first seed's
# offset from --seed: the three datasets draw different layouts)
PERTURBED = {"noise": 0.05, "detour": 0.8, "hesitate": 0.5, "miss": 1.0}
FAILING = {"noise": 0.08, "detour": 1.0, "hesitate": 0.7, "miss": 1.0}
SEED_OFFSET = {"expert": 0, "perturbed": 3000, "failing": 6000}


def qualities() -> dict:
    from sgdt.eval.reproduce import PERTURB

    return {"expert": (dict(PERTURB), False), "perturbed": (PERTURBED, False),
            "failing": (FAILING, True)}


def stage_collect(args, out: Path) -> dict:
    """The three datasets; their metadata by quality."""
    from sgdt.gcdt.dataset import META, collect
    from sgdt.parallel import Backend

    metas = {}
    for quality, (perturb, keep_failed) in qualities().items():
        folder = out / "data" / quality
        seed = args.seed + SEED_OFFSET[quality]
        want = {"task": "sandwich", "items": args.items, "episodes": getattr(args, quality),
                "seed": seed, "keep_failed": keep_failed, **perturb}
        name = f"sgdt/sandwich-{args.items}-v0"
        if (folder / META).is_file() and (folder / name).exists():
            meta = json.loads((folder / META).read_text())
            differs = {k: (meta.get(k), v) for k, v in want.items() if meta.get(k) != v}
            if differs:
                sys.exit(f"{folder} holds a dataset collected otherwise ({differs}: found, "
                         "asked); choose another --out or delete it")
            print(f"data {quality}: kept from an earlier run", flush=True)
        else:
            t0 = time.perf_counter()
            meta = collect("sandwich", args.items, want["episodes"], seed, perturb["noise"],
                           folder, detour=perturb["detour"], hesitate=perturb["hesitate"],
                           miss=perturb["miss"], backend=Backend(workers=args.workers),
                           keep_failed=keep_failed)
            _stage_seconds(out, f"collect-{quality}", time.perf_counter() - t0)
            print(f"data {quality}: {meta['kept']} of {meta['recorded']} episodes kept "
                  f"({meta['kept_failed']} failed) in {time.perf_counter() - t0:.0f} s",
                  flush=True)
        metas[quality] = meta
    return metas


def stage_train(args, out: Path, metas: dict) -> dict:
    """The checkpoint trained on all three datasets; its training record."""
    from sgdt.gcdt.model import GCDTConfig
    from sgdt.gcdt.train import TrainConfig, train

    ck = out / "checkpoint"
    data = [out / "data" / q for q in metas]
    shas = [metas[q]["sha256"] for q in metas]
    resume = False
    if (ck / "training.json").is_file():
        record = json.loads((ck / "training.json").read_text())
        if record.get("data_sha256") != shas or record["train"]["steps"] != args.steps \
                or record["train"]["seed"] != args.train_seed:
            sys.exit(f"{ck} was trained on other data or for another number of steps; choose "
                     "another --out or delete it")
        if record.get("step") == args.steps and "final_loss" in record:
            print(f"checkpoint: kept from an earlier run ({args.steps} steps)", flush=True)
            return record
        resume = True
    cfg = TrainConfig(steps=args.steps, seed=args.train_seed, threads=args.threads)
    t0 = time.perf_counter()

    def progress(step: int, loss: float) -> None:
        if step % 500 == 0 or step == args.steps:
            print(f"training: step {step}/{args.steps}, loss {loss:.5f}", flush=True)

    record = train([str(p) for p in data], ck, cfg, GCDTConfig(), resume=resume,
                   progress=progress)
    _stage_seconds(out, "train", time.perf_counter() - t0)
    return record


def stage_evaluate(args, out: Path) -> dict:
    """One Table 2 report per return-to-go mode, on the same validation seeds."""
    from sgdt.eval.table2 import evaluate, to_markdown
    from sgdt.io import write_report_files

    ck = out / "checkpoint"
    weights = hashlib.sha256((ck / "model.safetensors").read_bytes()).hexdigest()
    reports = {}
    for mode in args.modes:
        path = out / "eval" / f"{mode}.json"
        if path.is_file():
            report = json.loads(path.read_text())
            if (report.get("checkpoint_sha256"), report["episodes"], report["seeds"][0]) == (
                    weights, args.episodes, args.eval_seed):
                print(f"rtg {mode}: kept from an earlier run", flush=True)
                reports[mode] = report
                continue
        t0 = time.perf_counter()
        report = evaluate([str(ck)], "sandwich", args.items, args.episodes, args.eval_seed,
                          workers=args.workers, rtg=mode)
        report.update(checkpoint_sha256=weights, seconds=round(time.perf_counter() - t0, 1))
        write_report_files(out / "eval", mode, report, to_markdown(report))
        _stage_seconds(out, f"evaluate-{mode}", report["seconds"])
        col = report["columns"][0]
        print(f"rtg {mode}: {col['success_rate']:.0f} % physical success, "
              f"{col['mean_steps']:.1f} steps ({report['seconds']:.0f} s)", flush=True)
        reports[mode] = report
    return reports


def composition(metas: dict) -> dict:
    """Per quality: episodes recorded and kept, how many failed, their success and return."""
    rows = {}
    for quality, meta in metas.items():
        returns, finished = meta["episode_returns"], meta["episode_finished"]
        failed = [r for r, f in zip(returns, finished) if not f]
        rows[quality] = {
            "perturbation": {k: meta[k] for k in ("noise", "detour", "hesitate", "miss")},
            "keep_failed": meta["keep_failed"], "seeds": [meta["seeds"][0], meta["seeds"][-1]],
            "recorded": meta["recorded"], "kept": meta["kept"],
            "kept_failed": meta["kept_failed"],
            "finished_rate": 100 * sum(finished) / len(finished),
            "success_rate": 100 * meta["success_rate"],
            "mean_return": statistics.fmean(returns),
            "mean_return_failed": statistics.fmean(failed) if failed else None,
            "mean_steps": meta["steps"] / meta["kept"]}
    full = max(r for m in metas.values()
               for r, f in zip(m["episode_returns"], m["episode_finished"]) if f)
    for quality, meta in metas.items():  # a check: an unfinished subgoal earns nothing
        rows[quality]["failed_with_full_return"] = sum(
            not f and r >= full - 1e-3
            for r, f in zip(meta["episode_returns"], meta["episode_finished"]))
    return rows


def against_rules(reports: dict) -> dict:
    """Each mode's figures and, episode by episode on the same seeds, its difference from the
    rules' (success in points, steps), with normal 95 % intervals."""
    from sgdt.eval.table2 import mean_ci

    base = reports["rules"]["columns"][0]["episodes"] if "rules" in reports else None
    rows = {}
    for mode, report in reports.items():
        col = report["columns"][0]
        row = {k: col[k] for k in ("success_rate", "success_ci95", "mean_steps",
                                   "mean_steps_ci95", "subgoal_rate", "subgoal_rate_ci95")}
        if base is not None and mode != "rules":
            eps = col["episodes"]
            wins, wins_ci = mean_ci([100 * (e["success"] - b["success"])
                                     for e, b in zip(eps, base)])
            steps, steps_ci = mean_ci([e["steps"] - b["steps"] for e, b in zip(eps, base)])
            row.update(success_minus_rules=wins, success_minus_rules_ci95=wins_ci,
                       steps_minus_rules=steps, steps_minus_rules_ci95=steps_ci,
                       outcome_differs=sum(e["success"] != b["success"]
                                           for e, b in zip(eps, base)),
                       verdict=_verdict(wins, wins_ci, steps, steps_ci))
        rows[mode] = row
    return rows


def _verdict(wins: float, wins_ci: float, steps: float, steps_ci: float) -> str:
    """Whether a mode's differences from the rules lie outside their 95 % intervals, and
    which way: Algorithm 2 intends the rules to succeed more, in fewer steps."""
    def side(diff, ci, lower, higher):
        if math.isnan(ci) or abs(diff) <= ci:  # one episode, or zero within the interval
            return "no measurable difference"
        return lower if diff < 0 else higher

    return (f"success: {side(wins, wins_ci, 'lower than the rules', 'higher than the rules')}; "
            f"steps: {side(steps, steps_ci, 'fewer than the rules', 'more than the rules')}")


def to_markdown(report: dict) -> str:
    from sgdt.symbolic.splits import split_label

    a = report["args"]
    lines = ["# The return-to-go on data of mixed quality", "",
             f"A GCDT (the default config, {a['steps']} steps, seed {a['train_seed']}) trained on "
             f"three sandwich datasets of {a['items']} items, then run on "
             f"{a['episodes']} {split_label(a['eval_seed'])} episodes (seeds {a['eval_seed']}.."
             f"{a['eval_seed'] + a['episodes'] - 1}, the same for every mode). Written by "
             f"`benchmarks/rtg_study.py`; rerun: `.venv/bin/python benchmarks/rtg_study.py "
             f"--items {a['items']} --expert {a['expert']} --perturbed {a['perturbed']} "
             f"--failing {a['failing']} --seed {a['seed']} --steps {a['steps']} "
             f"--train-seed {a['train_seed']} --episodes {a['episodes']} "
             f"--eval-seed {a['eval_seed']} --modes {','.join(a['modes'])} --out DIR`.", "",
             "## The data", "",
             "| quality | perturbation (noise, detour, hesitate, miss) | failed kept | episodes "
             "kept / recorded | finished the plan | physical success | mean return | mean "
             "return of the failed | failed with the full return | mean steps |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for q, r in report["datasets"].items():
        p = r["perturbation"]
        failed = "-" if r["mean_return_failed"] is None else f"{r['mean_return_failed']:.2f}"
        lines.append(f"| {q} | {p['noise']}, {p['detour']}, {p['hesitate']}, {p['miss']} | "
                     f"{'yes' if r['keep_failed'] else 'no'} | {r['kept']} / {r['recorded']} | "
                     f"{r['finished_rate']:.0f} % | {r['success_rate']:.0f} % | "
                     f"{r['mean_return']:.2f} | {failed} | {r['failed_with_full_return']} | "
                     f"{r['mean_steps']:.1f} |")
    lines += ["", "Each subgoal's training rewards sum to 1 (a softmax of -d over its steps), so "
              "an episode that finishes has the return L whatever its length, and one cut short "
              "has the subgoals it completed (an unfinished subgoal earns nothing): the return "
              "tells failing from finishing, not slow from fast.", "",
              "## Return-to-go modes", "",
              "rules: α·L lowered by the paper's inference-stage rules; constant: α·L "
              "throughout; zero: 0 throughout; inverted: α·L minus the rules' token (from 0 up). "
              "Against the rules: the mean per-episode difference on the same seeds, normal "
              "95 % interval; Algorithm 2 intends the rules to succeed more, in fewer steps.", "",
              "| rtg | physical success [Wilson 95 %] | paper's metric | mean steps | success vs "
              "rules (points) | steps vs rules | outcome differs | outside the 95 % interval |",
              "|---|---|---|---|---|---|---|---|"]
    for mode, r in report["modes"].items():
        lo, hi = r["success_ci95"]
        vs = ("- | - | - | -" if "verdict" not in r else
              f"{r['success_minus_rules']:+.1f} ± {r['success_minus_rules_ci95']:.1f} | "
              f"{r['steps_minus_rules']:+.1f} ± {r['steps_minus_rules_ci95']:.1f} | "
              f"{r['outcome_differs']} | {r['verdict']}")
        lines.append(f"| {mode} | {r['success_rate']:.0f} % [{lo:.0f}, {hi:.0f}] | "
                     f"{r['subgoal_rate']:.1f} % | {r['mean_steps']:.1f} ± "
                     f"{r['mean_steps_ci95']:.1f} | {vs} |")
    seconds = report.get("stage_seconds", {})
    if seconds:
        lines += ["", "Stage times (s, when each last ran): " + ", ".join(
            f"{k} {v:.0f}" for k, v in seconds.items()) + "."]
    return "\n".join(lines) + "\n"


def _stage_seconds(out: Path, stage: str, seconds: float) -> None:
    from sgdt.io import atomic_write_text

    path = out / "stages.json"
    times = json.loads(path.read_text()) if path.is_file() else {}
    times[stage] = round(seconds, 1)
    atomic_write_text(path, json.dumps(times, indent=2) + "\n")


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--items", type=int, default=5, help="Sandwich size.")
    for quality in SEED_OFFSET:
        ap.add_argument(f"--{quality}", type=int, default=150,
                        help=f"Episodes to record for the {quality} dataset.")
    ap.add_argument("--seed", type=int, default=0, help="First training seed; the datasets "
                    "start at it, +3000 and +6000.")
    ap.add_argument("--steps", type=int, default=6000, help="Training steps.")
    ap.add_argument("--train-seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=0, help="torch threads in training "
                    "(0: all cores).")
    ap.add_argument("--episodes", type=int, default=100, help="Evaluation episodes per mode.")
    ap.add_argument("--eval-seed", type=int, default=20000, help="First evaluation seed "
                    "(validation: 20000-29999).")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--workers", type=int, default=1, help="Processes collecting and "
                    "evaluating.")
    args = ap.parse_args(argv)
    args.modes = [m for m in args.modes.split(",") if m]
    if unknown := sorted(set(args.modes) - set(MODES)):
        ap.error(f"unknown --modes {unknown}; choose from {', '.join(MODES)}")
    if not all(1 <= getattr(args, q) <= 3000 for q in SEED_OFFSET):
        ap.error("each dataset takes 1 to 3000 episodes (they start 3000 seeds apart)")
    if min(args.steps, args.episodes, args.workers) < 1:
        ap.error("--steps, --episodes and --workers must be at least 1")

    from sgdt.errors import SgdtError
    from sgdt.io import write_report_files

    start = time.perf_counter()
    try:
        metas = stage_collect(args, args.out)
        record = stage_train(args, args.out, metas)
        reports = stage_evaluate(args, args.out)
    except SgdtError as exc:
        sys.exit(f"rtg_study: {exc}")
    stages = args.out / "stages.json"
    report = {"args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
              "datasets": composition(metas),
              "checkpoint": {"steps": record["step"], "final_loss": record.get("final_loss"),
                             "data_sha256": record["data_sha256"]},
              "modes": against_rules(reports),
              "stage_seconds": json.loads(stages.read_text()) if stages.is_file() else {},
              "seconds": round(time.perf_counter() - start, 1)}
    js, md = write_report_files(args.out, "rtg-study", report, to_markdown(report))
    print(json.dumps({"json": str(js), "md": str(md), "seconds": report["seconds"]}))


if __name__ == "__main__":
    main()
