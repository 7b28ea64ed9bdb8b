"""Plan validation by simulation: which step fails, which grounded preconditions are false,
which goals are unmet. Uses unified-planning's sequential simulator (PDDL semantics).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Sequence

from sgdt.errors import UnsupportedError
from sgdt.symbolic.pddl import UP_LOCK
from sgdt.symbolic.plan import Step, parse_plan, to_up_plan

if TYPE_CHECKING:
    from sgdt.symbolic.pddl import Task


@dataclass
class Verdict:
    """The validator's answer; the JSON of ``sgdt validate --json`` is ``asdict`` of it."""

    valid: bool
    plan_length: int
    failed_step: int | None  # 1-based, None when every step applies
    reason: str
    unsatisfied: list[str] = field(default_factory=list)
    failed_action: str | None = None
    optimal_length: int | None = None
    optimal: bool | None = None

    def to_dict(self) -> dict:
        return asdict(self)

    def explain(self) -> str:
        """Plain-language report for people, several lines."""
        head = "VALID" if self.valid else "INVALID"
        lines = [f"{head}: {self.reason}"]
        lines += [f"  - {u}" for u in self.unsatisfied]
        if self.optimal_length is not None:
            verdict = "optimal" if self.optimal else "not optimal"
            lines.append(f"plan length {self.plan_length}, optimal length {self.optimal_length}:"
                         f" {verdict}")
        return "\n".join(lines)


def to_pddl(node) -> str:
    """A unified-planning expression written back as PDDL."""
    if node.is_fluent_exp():
        args = " ".join(to_pddl(a) for a in node.args)
        return f"({node.fluent().name}{' ' + args if args else ''})"
    if node.is_object_exp():
        return node.object().name
    if node.is_parameter_exp() or node.is_variable_exp():
        return "?" + (node.parameter().name if node.is_parameter_exp() else node.variable().name)
    if node.is_not():
        return f"(not {to_pddl(node.arg(0))})"
    if node.is_and() or node.is_or():
        op = "and" if node.is_and() else "or"
        return f"({op} {' '.join(to_pddl(a) for a in node.args)})"
    if node.is_exists() or node.is_forall():
        op = "exists" if node.is_exists() else "forall"
        vs = " ".join(f"?{v.name} - {v.type}" for v in node.variables())
        return f"({op} ({vs}) {to_pddl(node.arg(0))})"
    if node.is_equals():
        return f"(= {to_pddl(node.arg(0))} {to_pddl(node.arg(1))})"
    return str(node)


def _plain(node) -> str:
    """A false condition in plain words, e.g. '(on-table ham) is false'."""
    if node.is_not():
        return f"{to_pddl(node)} is false: {to_pddl(node.arg(0))} holds"
    return f"{to_pddl(node)} is false"


def simulator(pddl: "Task"):
    """unified-planning's sequential simulator for the task (checks skipped: we pre-check).
    A problem it cannot simulate (durative actions, processes, ...) is UnsupportedError."""
    from unified_planning.engines.sequential_simulator import UPSequentialSimulator


    kind = pddl.problem.kind
    supported = UPSequentialSimulator.supported_kind()
    missing = sorted(set(kind.features) - set(supported.features))
    if missing:
        raise UnsupportedError("sgdt validates sequential (classical) plans; this problem needs "
                               + ", ".join(f.lower().replace("_", " ") for f in missing),
                               source=pddl.domain_source)
    return UPSequentialSimulator(pddl.problem, error_on_failed_checks=False)


def _conjuncts(node) -> list:
    return [c for a in node.args for c in _conjuncts(a)] if node.is_and() else [node]


class Checker:
    """Evaluates grounded preconditions and goals of one task in simulator states."""

    def __init__(self, pddl: "Task"):
        from unified_planning.model.walkers import StateEvaluator

        self.pddl = pddl
        self.sim = simulator(pddl)
        self.env = pddl.problem.environment
        self.evaluator = StateEvaluator(pddl.problem)
        self.goals = [c for g in pddl.problem.goals for c in _conjuncts(g)]

    def _holds(self, node, state) -> bool:
        return self.evaluator.evaluate(node, state).bool_constant_value()

    def false_preconditions(self, state, ai) -> list:
        """Grounded precondition conjuncts of ``ai`` that do not hold in ``state``.

        Evaluated here rather than by the simulator, which refuses a grounding whose
        static preconditions are false instead of saying which ones are.
        """
        em = self.env.expression_manager
        binding = {em.ParameterExp(p): v for p, v in
                   zip(ai.action.parameters, ai.actual_parameters)}
        out = []
        for pre in ai.action.preconditions:
            for conjunct in _conjuncts(self.env.substituter.substitute(pre, binding)):
                if not self._holds(conjunct, state):
                    out.append(conjunct)
        return out

    def unmet_goals(self, state) -> list:
        return [g for g in self.goals if not self._holds(g, state)]


def validate_steps(pddl: "Task", steps: Sequence[Step], checker: Checker | None = None
                   ) -> Verdict:
    """Simulate ``steps`` from the initial state; stop at the first inapplicable step."""

    with UP_LOCK:
        return _validate_steps(pddl, steps, checker)


def _validate_steps(pddl: "Task", steps: Sequence[Step], checker: Checker | None) -> Verdict:
    checker = checker or Checker(pddl)
    state = checker.sim.get_initial_state()
    plan = to_up_plan(list(steps), pddl)
    for index, (step, ai) in enumerate(zip(steps, plan.actions), 1):
        false = checker.false_preconditions(state, ai)
        if false:
            words = [_plain(c) for c in false]
            return Verdict(False, len(steps), index,
                           f"step {index} ({step.verb()}) is not applicable: "
                           f"{len(words)} precondition(s) false", words, step.verb())
        state = checker.sim.apply(state, ai)
    unmet = checker.unmet_goals(state)
    if unmet:
        words = [f"goal {to_pddl(g)} is not reached" for g in unmet]
        return Verdict(False, len(steps), None,
                       f"every step applies, but {len(unmet)} goal(s) are unmet at the end",
                       words)
    return Verdict(True, len(steps), None, f"all {len(steps)} step(s) apply and every goal holds")


def validate(pddl: "Task", plan_text: str, source: str = "<plan>") -> Verdict:
    """Parse ``plan_text`` strictly (raises InputError on unreadable steps) and validate it."""
    return validate_steps(pddl, parse_plan(plan_text, pddl, source))
