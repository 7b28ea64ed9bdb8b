"""The distillation data: the planner's own prompt for each training problem, with an optimal
plan as the target.

Targets: Fast Downward solves every problem optimally; the target is the problem's canonical
optimal plan (each item picked, then put, in stack or packing order), checked by the validator
and of Fast Downward's optimal length. FD's own plans interleave the arms by tie-breaking rules
that the problem text does not show; ``--targets fd`` trains on them verbatim instead.

Goal variants: a share of a family's problems may be posed with another goal where the family
offers one (sorting's other target panels, ``TaskFamily.goal_variant``); the target is that
goal's plan, checked the same way.

Guidance: a share of grocery problems carries operator guidance that the domain leaves free
("Put the milk in bin_back_left."); its target is optimal under that added goal.

The examples are a pure function of the data settings; they are built once per ``--out`` folder
and kept there (``examples.jsonl``), and ``data_hash`` identifies them in the training record.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from sgdt.data import domain_path
from sgdt.io import atomic_write_text, sha256_file
from sgdt.planner.backend import render_plain
from sgdt.errors import InputError
from sgdt.planner.distill.config import DistillConfig
from sgdt.planner.parse import parse_llm_plan
from sgdt.planner.spelling import spelling
from sgdt.planner.prompts import TWO_ARM_DOMAINS, folder_sha256, planning_messages
from sgdt.symbolic.pddl import parse_task
from sgdt.symbolic.problems import (BIN_SLOTS, FOODS, canonical_plan, canonical_plan_from,
                                    generate)
from sgdt.symbolic.solve import solve
from sgdt.symbolic.splits import RESERVED, TRAIN, held_out_problem
from sgdt.symbolic.tasks import family
from sgdt.symbolic.validate import validate_steps


@dataclass
class Example:
    """One training problem: the prompt the planner sends for it and the plan to learn."""

    task: str
    seed: int
    change: int
    guidance: Optional[str]
    prompt: str
    target: str
    plan_length: int
    midtask: Optional[str] = None  # the disturbance whose perceived state the prompt poses
    retarget: bool = False  # posed with another goal than the episode's (goal_variant)


def spec_for(task: str, seed: int, change: int = 0):
    """The generated problem of a task name (``sandwich-N``, or a family's name: ``grocery``,
    ``sort``)."""
    if task.startswith("sandwich-"):
        return generate("sandwich", items=int(task.split("-")[1]), seed=seed, change=change)
    return generate(task, seed=seed)


def max_change(spec) -> int:
    """How many items of a sandwich recipe can change: its middle (the breads stay), at most
    as many as there are foods outside the recipe to swap in."""
    return min(len(spec.order) - 2, len([f for f in FOODS if f not in spec.order]))


def slot_guidance(spec, rng) -> tuple[str, str, str]:
    """(guidance text, item, slot) for a grocery spec."""
    item = spec.order[int(rng.integers(len(spec.order)))]
    slot = BIN_SLOTS[int(rng.integers(len(BIN_SLOTS)))]
    return f"Put the {item} in {slot}.", item, slot


def guided_plan(spec, item: str, slot: str) -> list[str]:
    """The canonical grocery plan with ``item`` in ``slot`` and the rest front to back."""
    free = [s for s in BIN_SLOTS if s != slot]
    lines = []
    for obj in spec.order:
        robot = spec.owners[obj]
        target = slot if obj == item else free.pop(0)
        lines += [f"PICK {robot} {obj}", f"PUT {robot} {obj} {target}"]
    return lines


def with_goal(problem_text: str, fact: str) -> str:
    """The problem with one more goal fact (for the guided optimum)."""
    k = problem_text.rindex("(:goal (and")
    head = k + len("(:goal (and")
    return problem_text[:head] + f"\n    {fact}" + problem_text[head:]


@dataclass(frozen=True)
class TrainingProblem:
    """One training problem before its target is made: a family, a seed and how it varies."""

    task: str
    seed: int
    change: int = 0
    guided: bool = False
    midtask: Optional[str] = None  # pose it from the state this disturbance leaves
    held: bool = False  # from such a state in which an arm holds an item, where one arises
    compile: bool = False  # a guidance sentence and its edits, not a plan
    retarget: bool = False  # posed with another goal (the family's goal_variant)
    exclude: tuple[str, ...] = ()  # held-out paraphrase files a compile sentence never says

    def spec(self):
        return spec_for(self.task, self.seed, self.change)

    def guidance(self, spec) -> tuple[str, str, str] | None:
        """(text, item, slot) of its slot guidance, or None."""
        return slot_guidance(spec, np.random.default_rng([self.seed, 7])) if self.guided \
            else None

    def sentence(self, spec):
        """(an operator's sentence, its edits) of a compile problem."""
        from sgdt.planner.distill.guidance import guidance_example, held_out_patterns

        return guidance_example(spec, np.random.default_rng([self.seed, 11]),
                                exclude=held_out_patterns(self.exclude))

    def goal_variant(self, spec):
        """(problem text, optimal plan) of its other goal."""
        return spec.family.goal_variant(spec, np.random.default_rng([self.seed, 13]))


def offers_goal_variants(task: str) -> bool:
    """Whether a task name's family poses its problems with other goals too."""
    return family(task.split("-")[0]).offers_goal_variants


# (spec, disturbance kind, episode seed) -> the perceived problem text, or None: the closed
# loop's (sgdt.monitor.midtask.perceived_problem), passed in by the command that trains
MidtaskSource = Callable[..., Optional[str]]
MIDTASK_KINDS = ("knock", "drop", "move")


def make_example(problem: TrainingProblem, targets: str, prompts: Path | None = None,
                 midtask: MidtaskSource | None = None) -> Example:
    """The example of one problem, its prompt rendered from ``prompts`` (default: the installed
    folder); RuntimeError if its target is not a valid optimal plan. A mid-task problem is
    posed from the state ``midtask`` perceives (the first of the kinds, from its own, that
    leaves a state to replan from, one where an arm holds an item first if the problem asks
    for it; its initial state if none does)."""
    task, seed = problem.task, problem.seed
    spec = problem.spec()
    if problem.compile:
        return _compile_example(problem, spec, prompts)
    domain_text = domain_path(spec.domain).read_text()
    problem_text = spec.to_pddl()
    variant = None
    if problem.retarget:
        problem_text, variant = problem.goal_variant(spec)
    if problem.midtask:
        if midtask is None:
            raise InputError("mid-task examples need a source of perceived states")
        k = MIDTASK_KINDS.index(problem.midtask)
        kinds = MIDTASK_KINDS[k:] + MIDTASK_KINDS[:k]
        tries = [(kind, True) for kind in kinds if problem.held] \
            + [(kind, False) for kind in kinds]
        for kind, held in tries:
            text = midtask(spec, kind, seed, held=True) if held else midtask(spec, kind, seed)
            if text is not None:
                return _midtask_example(problem, kind, domain_text, text, prompts)
    pddl = parse_task(domain_text, problem_text)
    guided = problem.guidance(spec)
    guidance = guided[0] if guided else None
    judge = pddl
    if guided:
        _, item, slot = guided
        judge = parse_task(domain_text, with_goal(problem_text, f"(in {item} {slot})"))
    optimum = solve(judge, "fast-downward-opt", 60.0)
    spell = spelling(pddl, prompts)  # the target is written in the model's argument order
    if targets == "fd":
        lines = spell.lines(optimum.plan)
    else:
        plan = variant if variant is not None else canonical_plan(spec)
        lines = guided_plan(spec, item, slot) if guided else spell.lines(plan)
    # the target is the text the model learns to write: read back with the model's own reader,
    # it must be a valid optimal plan (the one text round trip in sgdt that is the point)
    parsed = parse_llm_plan("\n".join(lines), judge, spell)
    verdict = validate_steps(judge, parsed.steps)
    if not (parsed.ok and verdict.valid and len(parsed.steps) == optimum.length):
        raise RuntimeError(f"target for {task} seed {seed} is not optimal: {verdict.reason}")
    system, first = planning_messages(pddl, guidance, prompts)
    return Example(task, seed, problem.change, guidance, render_plain(system, [first]),
                   "\n".join(lines) + "\n", len(lines), retarget=problem.retarget)


def _midtask_example(problem: TrainingProblem, kind: str, domain_text: str, text: str,
                     prompts: Path | None) -> Example:
    """The example of a perceived mid-task state: the natural optimal plan from it (Fast
    Downward's where that one is not of the optimal length)."""
    pddl = parse_task(domain_text, text)
    optimum = solve(pddl, "fast-downward-opt", 60.0)
    plan = canonical_plan_from(problem.task.split("-")[0], pddl.initial_facts())
    verdict = validate_steps(pddl, plan)
    spell = spelling(pddl, prompts)
    lines = spell.lines(plan if verdict.valid and len(plan) == optimum.length else optimum.plan)
    parsed = parse_llm_plan("\n".join(lines), pddl, spell)
    if not (parsed.ok and validate_steps(pddl, parsed.steps).valid
            and len(parsed.steps) == optimum.length):
        raise RuntimeError(f"mid-task target for {problem.task} seed {problem.seed} is not "
                           "optimal")
    system, first = planning_messages(pddl, None, prompts)
    return Example(problem.task, problem.seed, problem.change, None,
                   render_plain(system, [first]), "\n".join(lines) + "\n", len(lines), kind)


def _compile_example(problem: TrainingProblem, spec, prompts: Path | None) -> Example:
    """The example of a compile problem: the compiler's prompt for the sentence, the edits
    as the target (read back by the compiler's own reader: they must parse)."""
    from sgdt.planner.compile import ANSWER, compile_messages
    from sgdt.symbolic.guidance import Vocabulary, format_edits, parse_edits

    vocabulary = Vocabulary.of(spec)
    sentence, edits = problem.sentence(spec)
    target = format_edits(edits)
    if parse_edits(target, vocabulary) != edits:
        raise RuntimeError(f"compile target for {problem.task} seed {problem.seed} does not "
                           "read back")
    system, user = compile_messages(vocabulary, sentence, prompts)
    return Example(problem.task, problem.seed, 0, sentence,
                   render_plain(system, [user], ANSWER), target, len(edits), "compile")


def training_problems(cfg: DistillConfig) -> tuple[list[TrainingProblem], list[TrainingProblem]]:
    """(the training set's problems, the ones passed over): the k-th is of family
    ``tasks[k % len]``, on the next seed from ``cfg.seed``; a problem whose content an
    evaluation problem has (:func:`sgdt.symbolic.splits.held_out_problem`) is passed over and
    the next seed tried for the same family. InputError if the seeds run past the training
    split."""
    rng = np.random.default_rng([cfg.seed, 1])
    kept, skipped = [], []
    seed = cfg.seed
    while len(kept) < cfg.problems:
        if seed >= TRAIN.stop:
            raise InputError(f"{cfg.problems} training problems from seed {cfg.seed} run past "
                             f"seed {TRAIN.stop - 1}, the last of the training split")
        task = cfg.tasks[len(kept) % len(cfg.tasks)]
        change, guided = 0, False
        if task.startswith("sandwich") and rng.random() < cfg.changed_share:
            most = max_change(spec_for(task, seed))  # 0 for 8 items: every food is in the recipe
            change = int(rng.integers(1, most + 1)) if most else 0
        if task == "grocery":
            guided = bool(rng.random() < cfg.guided_share)
        midtask = None
        # drawn only when asked for, so the draws above stay those of a run without any
        held = compile_ = False
        if cfg.compile_share and rng.random() < cfg.compile_share:
            compile_, guided = True, False
        elif cfg.midtask_share and not guided and rng.random() < cfg.midtask_share:
            midtask = MIDTASK_KINDS[int(rng.integers(len(MIDTASK_KINDS)))]
            held = bool(cfg.midtask_held_share and rng.random() < cfg.midtask_held_share)
        retarget = bool(cfg.retarget_share and not (guided or midtask or compile_)
                        and offers_goal_variants(task) and rng.random() < cfg.retarget_share)
        problem = TrainingProblem(task, seed, change, guided, midtask, held, compile_, retarget,
                                  tuple(cfg.exclude_guidance) if compile_ else ())
        spec = problem.spec()
        guidance = problem.sentence(spec)[0] if compile_ else problem.guidance(spec)
        guidance = (guidance,) if compile_ else guidance
        (skipped if held_out_problem(spec, guidance and guidance[0]) else kept).append(problem)
        seed += 1
    return kept, skipped


def build_examples(cfg: DistillConfig, progress: Callable[[int, int], None] | None = None,
                   midtask: MidtaskSource | None = None) -> list[Example]:
    """The training set of :func:`training_problems`, each with its target."""
    out = []
    problems, _ = training_problems(cfg)
    for k, problem in enumerate(problems):
        out.append(make_example(problem, cfg.targets,
                                Path(cfg.prompts) if cfg.prompts else None, midtask))
        if progress:
            progress(k + 1, cfg.problems)
    return out


def data_hash(examples: list[Example]) -> str:
    """sha256 over the examples' prompts and targets, in order: what the model learns from."""
    h = hashlib.sha256()
    for ex in examples:
        h.update(json.dumps([ex.prompt, ex.target]).encode())
    return h.hexdigest()


def cached_examples(cfg: DistillConfig, out: Path,
                    progress: Callable[[str, int, int, dict], None] | None = None,
                    midtask: MidtaskSource | None = None) -> list[Example]:
    """The examples, built once per data configuration and kept in ``out/examples.jsonl``."""
    keys = ("tasks", "problems", "seed", "changed_share", "guided_share", "targets")
    wanted = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(cfg).items()
              if k in keys}
    # what else the examples depend on: the templates (another family's context and domain
    # where one is trained on: the two-arm families' keys stay as they were), and which
    # problems are held out
    others = tuple(sorted({family(t.split("-")[0]).domain for t in cfg.tasks}
                          - set(TWO_ARM_DOMAINS)))
    wanted["prompts_sha256"] = folder_sha256(Path(cfg.prompts) if cfg.prompts else None,
                                             others)
    if others:
        wanted["own_domains_sha256"] = hashlib.sha256(b"".join(
            domain_path(d).read_bytes() for d in others)).hexdigest()
    # which problems are held out: the reserved keys of the families trained on (a change of
    # a family's key, such as sorting's up to renaming, builds the examples again)
    from sgdt.symbolic.splits import reserved_keys

    trained = {t.split("-")[0] for t in cfg.tasks}
    keys = sorted(repr(k) for k in reserved_keys()[0] if k[0] in trained)
    wanted["held_out"] = (f"content keys of {RESERVED} test and validation seeds per family, "
                          f"sha256 {hashlib.sha256(chr(10).join(keys).encode()).hexdigest()}")
    if cfg.compile_share:  # (named only then, as the mid-task share below)
        from sgdt.planner.prompts import COMPILER_TEMPLATE, template

        wanted["compile_share"] = cfg.compile_share
        own = Path(cfg.prompts) if cfg.prompts else None  # (as compile_messages reads it)
        own = own if own is not None and (own / COMPILER_TEMPLATE).is_file() else None
        wanted["compile_sha256"] = hashlib.sha256(
            template(COMPILER_TEMPLATE, own).encode()).hexdigest()
        # the phrase grammar the sentences are drawn from, and what they never say
        from sgdt.planner.distill import guidance

        wanted["phrasings_sha256"] = hashlib.sha256(
            Path(guidance.__file__).read_bytes()).hexdigest()
        if cfg.exclude_guidance:
            wanted["exclude_guidance"] = {str(p): sha256_file(p) for p in cfg.exclude_guidance}
    if cfg.retarget_share:  # (named only then, as the mid-task share below)
        wanted["retarget_share"] = cfg.retarget_share
    if cfg.midtask_share:  # (named only then: a cache from before the option stays valid)
        wanted["midtask_share"] = cfg.midtask_share
        wanted["domains_sha256"] = hashlib.sha256(b"".join(
            domain_path(d).read_bytes() for d in ("sandwich-making", "grocery-packing")
        )).hexdigest()
    path = out / "examples.jsonl"
    try:
        head, *rows = path.read_text().splitlines()
        if json.loads(head) == wanted and len(rows) == cfg.problems:
            return [Example(**json.loads(r)) for r in rows]
    except (OSError, ValueError, TypeError):
        pass
    examples = build_examples(cfg, (lambda k, n: progress("data", k, n, {})) if progress else None,
                              midtask)
    atomic_write_text(path, "\n".join([json.dumps(wanted)] +
                                       [json.dumps(asdict(e)) for e in examples]) + "\n")
    return examples
