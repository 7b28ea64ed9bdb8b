"""The paper's five studies, each a function of a :class:`Runner` that runs its jobs and
returns its part of the report: ``{"paper": the paper's numbers, "ours": ours}``."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

from sgdt.errors import InputError
from sgdt.eval import paper
from sgdt.eval.reproduce.profiles import HELD_OUT, finetune_steps
from sgdt.eval.reproduce.runner import Job, Runner
from sgdt.eval.table1 import SORT_TASKS, evaluate_planner


def table1(r: Runner) -> dict:
    """The planner on held-out problems: each variant (adapter and prompts) with each decoding,
    one job per task, keyed by the adapter's, the prompts' and the task's domain's hashes (a
    retrained adapter, an edited template or a changed domain, which the prompt shows, is
    planned again)."""
    import hashlib

    from sgdt.data import domain_path
    from sgdt.eval.table1 import VARIANTS, variant_missing, variant_path, variant_sha

    def domain_tag(task: str, adapter, prompts) -> str:
        """The task's domain file; for a family beyond the two-arm ones (whose prompt files
        and adapter the variant's tag covers) also its own prompt files (context, argument
        order) and, for the default adapter, the family's own shipped one."""
        from sgdt.eval.table1 import problem_for
        from sgdt.io import sha256_file
        from sgdt.planner.adapter import default_adapter
        from sgdt.planner.prompts import TWO_ARM_DOMAINS, folder_sha256

        fam = problem_for(task, HELD_OUT).family
        digest = hashlib.sha256(domain_path(fam.domain).read_bytes())
        if fam.domain not in TWO_ARM_DOMAINS:
            digest.update(folder_sha256(Path(prompts) if prompts else None,
                                        (fam.domain,)).encode())
            own = default_adapter(fam.planner_adapter) if adapter == "default" else None
            digest.update(sha256_file(own, remember=True).encode() if own else b"none")
        if task == "grocery-compiled":  # the guidance compiler writes its goal: its adapter
            from sgdt.planner.compile import DEFAULT_COMPILER_ADAPTER  # and its prompt
            from sgdt.planner.prompts import COMPILER_TEMPLATE, template

            own = default_adapter(DEFAULT_COMPILER_ADAPTER)
            digest.update(sha256_file(own, remember=True).encode() if own else b"none")
            digest.update(template(COMPILER_TEMPLATE, None).encode())
        return digest.hexdigest()[:8]

    rows, missing = [], []
    for variant, cells in r.profile.table1.items():
        adapter, prompts = (variant_path(path) for path in VARIANTS[variant])
        reason = variant_missing(variant)
        if reason:  # an adapter trained, not shipped, and not trained yet: said missing
            missing.append({"variant": variant, "reason": reason,
                            "decodings": list(cells), "tasks": list(r.profile.planner_tasks)})
            continue
        tag = variant_sha(variant)[:10]
        tasks = r.profile.planner_tasks + (SORT_TASKS if variant in r.profile.table1_sort
                                           else ())
        for decoding, problems in cells.items():
            for task in tasks:
                def run(d=decoding, t=task, n=problems, a=adapter, p=prompts, v=variant):
                    report = evaluate_planner([t], n, HELD_OUT, [d], adapter=a,
                                              backend=r.backend, prompts=p)
                    [row] = report["rows"]
                    return {"models": report["models"], "row": {**row, "variant": v},
                            "split": report["split"],
                            "content_disjoint": report["content_disjoint"]}

                own = domain_tag(task, adapter, prompts)
                # greedy grammar decoding walks the grammar's lines since 2026-12-25: its
                # records under the plain name were decoded with the GBNF mask
                how = "grammar-lines" if decoding == "grammar" else decoding
                job = Job(f"planner-{variant}-{tag}-{how}-{task}-d{own}-"
                          f"s{HELD_OUT}-n{problems}",
                          "planner", problems, run)
                rows.append(r.do(job)["row"])
    return {"paper": paper.TABLE1, "ours": rows, **({"missing": missing} if missing else {})}


def _sandwich_data(r: Runner, obs: Optional[str] = None) -> list[Job]:
    """The default checkpoint's recipe's data jobs: 5, 6 and 8 items."""
    return [r.data("sandwich", n, r.profile.collect, seed, obs=obs)
            for n, seed in ((5, 0), (6, 1000), (8, 2000))]


def _default_job(r: Runner) -> Callable[[list[dict]], Job]:
    """The default checkpoint's training job from its data's results (the shipped checkpoint
    stands in when it matches the recipe)."""
    return lambda rows: r.model("default", rows, r.profile.steps, shipped="default")


def _default(r: Runner) -> dict:
    """The default checkpoint, its weights at hand (to fine-tune from)."""
    _, [model] = r.given(_sandwich_data(r), lambda rows: [_default_job(r)(rows)])
    return r.do(model)


def table2(r: Runner) -> dict:
    """Both observations, each trained on the same episodes with and without goal tokens:
    the default one ("with", "without") and the other ("<other>_obs_with", ...)."""
    from sgdt.sim.encoder import DEFAULT_OBS

    other = other_obs(DEFAULT_OBS)
    p = r.profile
    # objects the model has never seen (three of the recipe's foods swapped for unseen ones):
    # the case where the two observations could part, for choosing the default
    both = ("with", column(other, True, DEFAULT_OBS))  # the two observations, goal tokens on
    ours: dict = {str(n): {} for n in (5, 6, 8)}
    unseen: dict = {split: {str(n): {} for n in (5, 6)} for split in ("test", "validation")}
    valid: dict = {str(n): {} for n in (5, 6, 8)}
    for obs in (DEFAULT_OBS, other):
        for goals in (True, False):
            key = column(obs, goals, DEFAULT_OBS)
            name = f"{obs}-obs-{'with' if goals else 'without'}-subgoals"
            build = _default_job(r) if key == "with" else \
                (lambda rows, name=name, goals=goals: r.model(name, rows, p.steps,
                                                              use_goals=goals))
            label = "default" if key == "with" else name
            cells = [(ours, str(n), dict(items=n)) for n in (5, 6, 8)]
            if key in both:
                # the default observation is chosen on validation episodes; the test split
                # only reports
                cells += [(valid, str(n), dict(items=n, split="validation")) for n in (5, 6, 8)]
                cells += [(unseen[split], str(n), dict(items=n, change=3, unseen=True,
                                                       split=split))
                          for split in ("test", "validation") for n in (5, 6)]
            _, results = r.scored(_sandwich_data(r, obs), build,
                                  [dict(task="sandwich", label=label, **c) for *_, c in cells])
            for (table, n, _), result in zip(cells, results):
                table[n][key] = result
    return {"paper": paper.TABLE2, "default_obs": DEFAULT_OBS, "ours": ours,
            "sort": _sort_row(r),
            "unseen_3": unseen["test"], "validation": valid,
            "validation_unseen_3": unseen["validation"],
            "observation": choose_observation(valid, unseen["validation"], DEFAULT_OBS),
            "observation_if_chosen_on_test": choose_observation(ours, unseen["test"],
                                                                DEFAULT_OBS)}


def _sort_row(r: Runner) -> dict:
    """Cube sorting's row (three arms; the paper has none): its GCDT (the shipped
    checkpoints/sort stands in when the recipe is its own), trained on any-placement layouts,
    on the test split's any-placement layouts and RoCo's own, goal tokens on, open loop, one
    step at a time."""
    from sgdt.symbolic.tasks import family

    rules = list(family("sort").table2_layouts)  # roco, any
    p = r.profile
    data = [r.data("sort", 3, p.sort_collect, 0, obs="paper")]
    _, results = r.scored(data, lambda rows: r.model("sort", rows, p.sort_steps,
                                                     shipped="sort"),
                          [dict(task="sort", items=3, label="sort", layout=rule)
                           for rule in rules])
    return dict(zip(rules, results))


def column(obs: str, goals: bool, default: str) -> str:
    """Table 2's key of ``obs`` with or without goal tokens: "with" / "without" for the
    default observation, "<obs>_obs_with" / "<obs>_obs_without" for the other."""
    key = "with" if goals else "without"
    return key if obs == default else f"{obs}_obs_{key}"


def other_obs(obs: str) -> str:
    """The observation that is not ``obs``."""
    from sgdt.sim.encoder import OBS_DIMS

    [other] = [o for o in OBS_DIMS if o != obs]
    return other


def choose_observation(table: dict, unseen: dict, default: str) -> dict:
    """Which observation the rule picks from Table 2's cells and the unseen foods' (goal tokens
    on; ``default`` is the one in the "with" columns): the paper's state if its physical
    success is as high as the subgoal observation's in every cell and it takes no more steps
    on average over them; the subgoal observation otherwise."""
    key = {obs: column(obs, True, default) for obs in ("paper", "subgoal")}
    state, subgoal = key["paper"], key["subgoal"]
    cells = [(f"{n} items", row) for n, row in table.items()] + \
        [(f"{n} items, 3 unseen foods", row) for n, row in unseen.items()]
    short = [f"{name}: {row[state]['success_rate']:.0f} % against "
             f"{row[subgoal]['success_rate']:.0f} %" for name, row in cells
             if row[state]["success_rate"] < row[subgoal]["success_rate"]]
    steps = {obs: sum(row[key[obs]]["mean_steps"] for _, row in cells) / len(cells)
             for obs in ("paper", "subgoal")}
    pick = "paper" if not short and steps["paper"] <= steps["subgoal"] else "subgoal"
    return {"pick": pick, "default": default, "agrees": pick == default,
            "paper_state_short": short, "mean_steps": steps}


def zero_shot(r: Runner) -> dict:
    """The default's recipe on 5 and 6 items only, evaluated on 8."""
    p = r.profile
    _, [score] = r.scored([r.data("sandwich", n, p.collect, seed)
                           for n, seed in ((5, 0), (6, 1000))],
                          lambda rows: r.model("zero-shot-5-6", rows, p.steps,
                                               shipped="zero-shot-5-6"),
                          [dict(task="sandwich", items=8, label="zero-shot-5-6")])
    return {"paper": paper.ZERO_SHOT,
            "ours": {"trained_on": [5, 6], "evaluated_on": 8, **score}}


def changed_items(r: Runner) -> dict:
    """The default checkpoint on 5- and 6-item recipes with 1 to 3 items swapped for other
    known foods or for foods no training episode contains."""
    from sgdt.symbolic.problems import generate

    ours: dict = {"known": {}, "unseen": {}}
    cells = []
    for kind in ("known", "unseen"):
        for n in (5, 6):
            row = ours[kind].setdefault(str(n), {})
            for k in (1, 2, 3):
                try:
                    generate("sandwich", items=n, change=k, seed=HELD_OUT, unseen=kind == "unseen")
                except InputError as exc:  # a 6-item recipe has only two known foods outside
                    row[str(k)] = {"impossible": str(exc)}
                    continue
                cells.append((row, str(k), dict(task="sandwich", items=n, change=k,
                                                unseen=kind == "unseen", label="default")))
    _, results = r.scored(_sandwich_data(r), _default_job(r), [c for *_, c in cells])
    for (row, k, _), result in zip(cells, results):
        row[k] = result
    return {"paper": paper.CHANGED_ITEMS, "ours": ours}


def cross_task(r: Runner) -> dict:
    """The few-shot curves: the default (sandwich) fine-tuned on grocery episodes and a
    grocery-only model fine-tuned on 5-item sandwich episodes, at each sample count of the
    profile and with each fine-tuning seed; the base models zero-shot as the 0-sample point."""
    p = r.profile
    default = _default(r)
    _, [model] = r.given([r.data("grocery", 6, 3 * p.collect, 4000)],
                         lambda rows: [r.model("grocery-pretrained", rows, p.steps,
                                               shipped="grocery-pretrained")])
    pre = r.do(model)
    directions = (("sandwich_to_grocery", default, "grocery", 6, 3000, ("sandwich", 5, 0)),
                  ("grocery_to_sandwich", pre, "sandwich", 5, 5000, ("grocery", 6, 4000)))
    ours: dict = {direction[0]: {} for direction in directions}
    data, specs = {}, []
    # the goal's point (20 samples) trains first in both directions, so that a run cut short
    # has answered it; then the others, smallest first (all data is collected before: minutes)
    order = sorted(p.samples, key=lambda n: (n != 20, n))
    for n in order:
        for direction, base, task, items, seed0, source in directions:
            # replayed episodes: the first of each pre-training set (the same seeds, so the
            # same episodes the base model was trained on)
            collect = [r.data(task, items, n, seed0)] + \
                ([r.data(source[0], source[1], p.replay * n, source[2])] if p.replay else [])

            def point(rows: list[dict]) -> list[dict]:
                return [{"model": {"name": f"{direction}-n{n}-seed{s}", "data": rows,
                                   "steps": finetune_steps(p, n), "init": base["path"],
                                   "lr": 3e-4, "seed": s},
                         "score": {"task": task, "items": items,
                                   "label": f"{direction}-n{n}-seed{s}"}}
                        for s in p.finetune_seeds]

            # the data's hashes name the point's jobs; its episodes are needed only to train
            rows, _ = r.given(collect, lambda rows: [r.trained_and_scored_jobs(spec)[1]
                                                     for spec in point(rows)])
            data[direction, n] = rows
            specs += point(rows)
    for direction, base, task, items, _, _ in directions:
        zero = r.do(r.evaluate(base["path"], task, items, label=f"{direction}-base"))
        ours[direction]["0"] = {"runs": [zero["success_rate"]], "mean": zero["success_rate"],
                                "paper_metric": [zero["subgoal_rate"]]}
    results = iter(r.trained_and_scored(specs))
    for n in order:
        for direction, *_ in directions:
            scores = [next(results) for _ in p.finetune_seeds]
            runs = [s["success_rate"] for s in scores]
            few, *replayed = data[direction, n]  # (episodes kept: a stalled one is dropped)
            ours[direction][str(n)] = {"runs": runs, "mean": sum(runs) / len(runs),
                                       "spread": [min(runs), max(runs)],
                                       "paper_metric": [s["subgoal_rate"] for s in scores],
                                       "kept": few["kept"],
                                       "replayed": replayed[0]["kept"] if replayed else 0}
    for direction in ours:  # the report's points in sample order
        ours[direction] = dict(sorted(ours[direction].items(), key=lambda kv: int(kv[0])))
    return {"paper": paper.CROSS_TASK, "ours": ours}


STUDIES = ("table1", "table2", "zero_shot", "changed_items", "cross_task")
RUNNERS: dict[str, Callable[[Runner], dict]] = {
    "table1": table1, "table2": table2, "zero_shot": zero_shot,
    "changed_items": changed_items, "cross_task": cross_task}
