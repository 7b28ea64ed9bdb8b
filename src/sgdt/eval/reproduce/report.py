"""The report of a reproduction run: report.json, report.md beside it (ours and the paper's
numbers, table by table, and the few-shot figure), and the generated section of a README."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Optional

from sgdt.errors import InputError
from sgdt.eval import paper
from sgdt.eval.reproduce.plot import plot_cross_task
from sgdt.eval.reproduce.profiles import HELD_OUT
from sgdt.eval.reproduce.runner import plain
from sgdt.eval.reproduce.studies import column, other_obs
from sgdt.eval.table2 import wilson
from sgdt.io import atomic_write_text


def write(out: Path, report: dict) -> None:
    """DIR/report.json, the few-shot figure (when the report has the study) and report.md."""
    figure = out / "cross-task.png"
    atomic_write_text(out / "report.json", json.dumps(report, indent=1, default=plain) + "\n")
    if "cross_task" in report:
        plot_cross_task(report["cross_task"], figure)
    atomic_write_text(out / "report.md", to_markdown(report, figure.name))


README_BEGIN = "<!-- sgdt reproduce --readme: begin (generated from report.json; do not edit) -->"
README_END = "<!-- sgdt reproduce --readme: end -->"


def update_readme(readme: Path, report: dict, figure: str) -> None:
    """Rewrite the part of ``readme`` between README_BEGIN and README_END from ``report``
    (headings one level down, the figure at ``figure``, relative to the README)."""
    text = readme.read_text()
    if README_BEGIN not in text or README_END not in text:
        raise InputError(f"{readme} has no generated section: add the lines {README_BEGIN!r} "
                         f"and {README_END!r} where it goes", source=str(readme))
    head, rest = text.split(README_BEGIN, 1)
    _, tail = rest.split(README_END, 1)
    body = to_markdown(report, figure).replace("\n## ", "\n### ").replace(
        "# The paper's studies, reproduced\n", "", 1)
    atomic_write_text(readme, f"{head}{README_BEGIN}\n{body.strip()}\n{README_END}{tail}")


def _pct(x: Optional[float]) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f} %"


def _rate(percent: Optional[float], n: int) -> str:
    """A rate over ``n`` problems given in percent, with its Wilson 95 % interval."""
    if percent is None or not n:
        return "-"
    _, lo, hi = wilson(round(percent * n / 100), n)
    return f"{percent:.1f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def _cell(result: dict) -> str:
    if "impossible" in result:
        return "cannot be built"
    lo, hi = result["success_ci95"]
    return (f"{result['success_rate']:.1f} % [{lo:.1f}, {hi:.1f}] "
            f"(paper's metric {result['subgoal_rate']:.1f} %)")


OBS_TEXT = {"paper": "the paper's state", "subgoal": "the subgoal observation"}


def _observation_lines(table2: dict) -> list[str]:
    unseen, choice = table2["unseen_3"], table2["observation"]
    default = table2["default_obs"]
    other = other_obs(default)
    cells = "; ".join(f"{n} items, {OBS_TEXT[default]} {_cell(row['with'])}, "
                      f"{OBS_TEXT[other]} {_cell(row[column(other, True, default)])}"
                      for n, row in unseen.items())
    steps = choice["mean_steps"]
    mean = (f"{steps['paper']:.1f} steps on average over these cells against "
            f"{steps['subgoal']:.1f}")
    where = ("on the validation episodes (seeds from 20000: the same cells, Table 2's sizes "
             "and the unseen foods)" if "validation" in table2 else "on these cells")
    if choice["pick"] == "paper":
        verdict = (f"Chosen {where}: the paper's state does at least as well with goal tokens "
                   f"in every cell ({mean})")
    else:
        verdict = (f"Chosen {where}: the paper's state does not do at least as well with goal "
                   "tokens (" + ("; ".join(choice["paper_state_short"])
                                 or "no cell lower in success") + f"; {mean})")
    verdict += (f", so {OBS_TEXT[choice['pick']]} is the default, as shipped." if choice["agrees"]
                else f": the rule picks {OBS_TEXT[choice['pick']]}, but the shipped default "
                f"reads {OBS_TEXT[default]}.")
    on_test = table2.get("observation_if_chosen_on_test")
    if on_test is not None:
        verdict += (" Chosen on the test episodes the rule would pick the same."
                    if on_test["pick"] == choice["pick"] else
                    f" Chosen on the test episodes it would pick {OBS_TEXT[on_test['pick']]}.")
    return [f"With three of the recipe's foods swapped for foods no training episode contains "
            f"(goal tokens on): {cells}. {verdict}", ""]


DIFFERENCES = [
    "What differs from the paper, wherever our numbers stand beside its own:",
    "",
    "- **Benchmark.** Ours is a PyBullet re-creation of RoCoBench's two tasks, not RoCo's "
    "MuJoCo scenes. In sandwich making a second UR5e stands where RoCo has a humanoid.",
    "- **Physics of the arms.** The arms are kinematic and follow their waypoints exactly (no "
    "tracking error unless `--tracking-noise` adds one). A grasp is a fixed constraint, and "
    "an item is released by itself once within 2 cm of its target.",
    "- **Planner.** Gemma 3 270M with a LoRA distilled from Fast Downward's optimal plans on "
    "these task families, against the paper's LLaMA-3.1 8B prompted with examples. By default "
    "the task context also spells out the stack or packing order with each item's owner (the "
    "digest), which the paper's prompt does not; the `no-digest` rows leave it out.",
    "- **Metrics.** The paper reports the share of subgoals reached within 0.1. Ours is "
    "physical success: the items really placed and no arm in collision. The paper's metric "
    "stands beside it.",
]
"""Said next to every comparison with the paper (until the RoCoBench backend measures on the
paper's own benchmark)."""


def to_markdown(report: dict, figure: str = "cross-task.png") -> str:
    """report.md: each study's table, ours beside the paper's (the figure at ``figure``)."""
    p = report["profile"]
    strict = report.get("judged_by") == "strict"
    success = ("each sandwich item resting on the one before it, each grocery item in a bin "
               "slot of its own, and no arm in collision; RoCo's looser touching check is each "
               "evaluation's contact_success" if strict else
               "items placed as RoCo's touching check judges it, before the strict check, and "
               "no arm in collision")
    disjoint = bool(report.get("held_out"))
    split = ("test episodes per cell, none with a training episode's layout" if disjoint
             else "held-out episodes per cell, apart from training by seed only")
    lines = ["# The paper's studies, reproduced", "",
             f"Profile `{p['name']}`: {p['episodes']} {split} (seeds from "
             f"{HELD_OUT}); physical success ({success}) with 95 % Wilson intervals; the "
             "paper's metric (subgoals reached within 0.1) beside it. The paper reports its "
             "metric only."
             + (" Smoke profile: tiny data and training, the numbers mean nothing."
                if p["name"] == "smoke" else ""), "", *DIFFERENCES, ""]
    if "table1" in report:
        lines += ["## Table 1: the planner", "", "Accuracy: plans from the LLM that are "
                  "valid and optimal (in grocery-guided and grocery-compiled, that also follow the "
                  "operator's guidance: in grocery-compiled it is compiled by the guidance "
                  "compiler into the problem's goal, then planned); replans: mean over all "
                  "problems (a fallback counts five). "
                  "Variants: `default` the shipped adapter, `none` the base model, "
                  "`default-no-digest` the shipped adapter on prompts without the order digest, "
                  "`no-digest` the adapter trained on those prompts. Decodings: `free` plain "
                  "text; `grammar` only the domain's actions over typed objects (greedy: one "
                  "choice a line among the lines the plan grammar allows); `state` only the "
                  "actions applicable in the current symbolic state (in grocery packing "
                  "every applicable action is a step of an optimal plan: each PICK waits "
                  "for the previous item's PUT and nothing is put back, so only the slot is "
                  "chosen, and a random choice among them plans all 60 test plans of "
                  "`benchmarks/state_random_baseline.py`: that cell says nothing of the "
                  "model; in sandwich making and sorting it plans none of 60 a cell). "
                  + (f"Test problems (seeds from {HELD_OUT}) whose content no training problem "
                     "has." if report.get("held_out") else f"Held-out problems (seeds from "
                     f"{HELD_OUT}), apart from training by seed only.")
                  + " First attempt: valid and optimal (and followed) with no replan. "
                  "Intervals are 95 % Wilson intervals over the cell's problems; seconds are "
                  "a plan's mean, replans included.",
                  "", "| variant | decoding | task | problems | ours: accuracy [95 %] / "
                  "replans | first attempt [95 %] | s a plan | paper |",
                  "|---|---|---|---|---|---|---|---|"]
        for row in report["table1"]["ours"]:
            theirs = paper.TABLE1.get(row["task"], {})
            lines.append(f"| {row.get('variant', row['adapter'])} | {row['decoding']} | "
                         f"{row['task']} | {row['problems']} | "
                         f"{_rate(row['accuracy'], row['problems'])} / "
                         f"{row['avg_replans']:.2f} | "
                         f"{_rate(row.get('first_attempt_accuracy'), row['problems'])} | "
                         f"{row.get('mean_seconds', float('nan')):.1f} | "
                         f"{_pct(theirs.get('accuracy'))} / {theirs.get('replans', '-')} |")
        lines.append("")
        for gap in report["table1"].get("missing", []):
            lines += [f"Not run: variant `{gap['variant']}` ({', '.join(gap['decodings'])} "
                      f"decoding, {len(gap['tasks'])} tasks): {gap['reason']}.", ""]
    if "table2" in report:
        default = report["table2"]["default_obs"]
        other = other_obs(default)
        lines += ["## Table 2: with and without subgoals", "",
                  "The paper's state holds both tools, every object and the flag, so that the "
                  "subgoal reaches the model only through its goal tokens; the subgoal "
                  "observation holds the tools, the current subgoal's object and target and the "
                  f"flag. The default reads {OBS_TEXT[default]}. Each is trained on the same "
                  "expert episodes with and without goal tokens.", "",
                  "| items | observation | with subgoals | without | paper, with / without | "
                  "steps with subgoals: ours / paper |", "|---|---|---|---|---|---|"]
        for n, row in report["table2"]["ours"].items():
            theirs = paper.TABLE2[n]
            for label, w, wo in ((f"{OBS_TEXT[default]} (default)", "with", "without"),
                                 (OBS_TEXT[other], column(other, True, default),
                                  column(other, False, default))):
                lines.append(f"| {n} | {label} | {_cell(row[w])} | {_cell(row[wo])} | "
                             f"{theirs['with']:.2f} % / {theirs['without']:.2f} % | "
                             f"{row[w]['mean_steps']:.1f} / {theirs['length']} |")
        lines.append("")
        if "sort" in report["table2"]:
            sort = report["table2"]["sort"]
            lines += ["Cube sorting (three arms, handovers; sgdt's PyBullet scene; the paper "
                      "reports no sorting row): the GCDT with subgoals, open loop, one step at "
                      "a time, on the test split's layouts.", "",
                      "| layouts | with subgoals | mean steps |", "|---|---|---|"]
            for rule, label in (("any", "any placement"),
                                ("roco", "RoCo's (3 handovers or more)")):
                if rule in sort:
                    lines.append(f"| {label} | {_cell(sort[rule])} | "
                                 f"{sort[rule]['mean_steps']:.1f} |")
            lines.append("")
        if "observation" in report["table2"]:
            lines += _observation_lines(report["table2"])
    if "zero_shot" in report:
        z = report["zero_shot"]["ours"]
        lines += ["## Zero-shot: trained on 5 and 6 items, evaluated on 8", "",
                  f"Ours: {_cell(z)}; paper: {paper.ZERO_SHOT['success']:.2f} %.", ""]
    if "changed_items" in report:
        lines += ["## Changed items", "", "| items | changed | ours, known foods | "
                  "ours, unseen foods | paper |", "|---|---|---|---|---|"]
        ours = report["changed_items"]["ours"]
        for n in ("5", "6"):
            for k in ("1", "2", "3"):
                lines.append(f"| {n} | {k} | {_cell(ours['known'][n][k])} | "
                             f"{_cell(ours['unseen'][n][k])} | "
                             f"{paper.CHANGED_ITEMS[n][k]:.2f} % |")
        lines.append("")
    if "cross_task" in report:
        replay = p.get("replay", 0)
        lines += ["## Few-shot cross-task adaptation", "", f"![cross-task]({figure})", "",
                  "Each point fine-tunes the pre-trained model for "
                  + (f"{p['steps_per_sample']} steps per episode of the new task, at most "
                     f"{p['finetune_steps']}, on that many episodes"
                     if p.get("steps_per_sample") else
                     f"{p['finetune_steps']} steps on that many episodes of the new task")
                  + (f" and {replay} times as many of the pre-training task, replayed"
                     if replay else "") + ". "
                  "Ours: physical success, the mean over fine-tuning seeds (each run in "
                  "brackets), and the paper's metric after the slash; the paper: its metric.", "",
                  "| samples | sandwich → grocery: ours (runs) / paper's metric | paper | "
                  "grocery → sandwich-5: ours (runs) / paper's metric | paper |",
                  "|---|---|---|---|---|"]
        ours, theirs = report["cross_task"]["ours"], paper.CROSS_TASK
        counts = sorted({int(n) for d in ours.values() for n in d})
        for n in counts:
            cells = []
            for d in ("sandwich_to_grocery", "grocery_to_sandwich"):
                got = ours[d].get(str(n))
                runs = ", ".join(f"{x:.0f}" for x in got["runs"]) if got else ""
                metric = sum(got["paper_metric"]) / len(got["paper_metric"]) if got else None
                cells += [f"{_pct(got['mean'])} ({runs}) / {_pct(metric)}" if got else "-",
                          _pct(theirs[d].get(str(n)))]
            lines.append(f"| {n} | " + " | ".join(cells) + " |")
        lines.append("")
    if "seconds" in report:
        lines += [f"Wall time: {report['seconds']:.0f} s, added up over the runs that wrote "
                  "this report (a job finished in one is not run again in the next).", ""]
    return "\n".join(lines)
