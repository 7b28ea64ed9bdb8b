"""Operator guidance as edits of the problem: the guidance language.

The LLM compiles an operator's words into a few typed edits over the problem's own objects
(:mod:`sgdt.planner.compile`); this module is the language itself: read and write the
edits, say them in plain words, and apply them to a :class:`~sgdt.symbolic.problem.Problem`,
so that the LLM's draft, the validator, the optimality check and Fast Downward's fallback all
work on the changed problem and every plan that leaves the planner obeys the guidance.

One edit a line, in the form the compiler writes:

  PLACE item slot      the item goes into that slot (grocery): the goal fact (in item slot)
  ASSIGN item robot    that robot handles the item: (belongs-to item robot); refused where the
                       robot cannot reach the item (the caller's ``reaches`` hook)
  BEFORE item item     the first item is placed before the second: the recipe's or the
                       packing's order changes (next-item / after), or already holds
  FIRST robot          that robot starts: grocery turns start with it (the paper's closest-
                       first rule from that arm); a sandwich's first item must be its own
  OMIT item            the item is left out of the recipe or the packing (it stays on the table)
  REPLACE item item    the second item takes the first one's place in the recipe (sandwich)
  AVOID slot           no item goes into that slot (grocery): its (slot-free slot) is removed
  UNKNOWN word         the guidance asks for what no edit says (an object the problem does not
                       have, say): always refused

Neither domain needed a new predicate: an order is the problem's own chain of ``next-item``
or ``after`` facts, a slot to avoid is one that is not free, an assignment is ``belongs-to``.
Edits that change the episode itself (order, owners, the recipe) change the problem's
:class:`~sgdt.symbolic.problems.TaskSpec`, so the simulator's success check and the closed
loop's perceived problems follow them; PLACE, AVOID and ASSIGN are also kept as facts
(:func:`constrain`), which the closed loop applies to each problem it perceives.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Callable, Iterable, Optional

from sgdt.errors import EXIT_INVALID, InputError, SgdtError
from sgdt.symbolic.problems import BIN_SLOTS, closest_first

_LAYOUT_LINE = re.compile(r"^;\s*sgdt-spec\s", re.MULTILINE)


def _has_layout(text: str) -> bool:
    return bool(_LAYOUT_LINE.search(text))

if TYPE_CHECKING:
    from sgdt.symbolic.problem import Problem
    from sgdt.symbolic.problems import TaskSpec


class GuidanceRefused(SgdtError):
    """Guidance that cannot be followed: unknown, ambiguous, contradictory or unsolvable.
    Exit status 1 (the CLI's 'invalid'): the problem was read, the guidance is refused."""

    exit_code = EXIT_INVALID


# kind -> (argument roles, the task families it applies to)
KINDS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "PLACE": (("item", "slot"), ("grocery",)),
    "ASSIGN": (("item", "robot"), ("sandwich", "grocery")),
    "BEFORE": (("item", "item"), ("sandwich", "grocery")),
    "FIRST": (("robot",), ("sandwich", "grocery")),
    "OMIT": (("item",), ("sandwich", "grocery")),
    "REPLACE": (("item", "item"), ("sandwich",)),
    "AVOID": (("slot",), ("grocery",)),
    "UNKNOWN": (("word",), ("sandwich", "grocery")),
}
# the order :func:`apply` takes them in: what is in the order, who starts, where each item
# stands in it, who handles it, then the facts
_STAGES = ("OMIT", "REPLACE", "FIRST", "BEFORE", "ASSIGN", "PLACE", "AVOID")
FACT_KINDS = ("PLACE", "AVOID", "ASSIGN")
WORD = re.compile(r"^[a-z][a-z0-9_\-]*$")


@dataclass(frozen=True)
class Edit:
    """One edit of a problem: a kind of :data:`KINDS` and its arguments (object names)."""

    kind: str
    args: tuple[str, ...]

    def line(self) -> str:
        """The edit as the compiler writes it: ``PLACE milk bin_back_left``."""
        return " ".join((self.kind, *self.args))

    def constrain(self, problem_text: str) -> str:
        """A PDDL problem text with this edit's facts in it (PLACE: a goal fact; OMIT: the
        item on the table as a goal fact, so one held already is put back; AVOID: the slot no
        longer free; ASSIGN: the owner replaced; any other: the text as it is)."""
        return _constrain(self, problem_text)

    def words(self) -> str:
        """The edit in plain words, for the operator to confirm."""
        a = [_spoken(x) for x in self.args]
        return {
            "PLACE": lambda: f"the {a[0]} goes into {a[1]}",
            "ASSIGN": lambda: f"{a[1]} handles the {a[0]}",
            "BEFORE": lambda: f"the {a[0]} is placed before the {a[1]}",
            "FIRST": lambda: f"{a[0]} goes first",
            "OMIT": lambda: f"the {a[0]} is left out",
            "REPLACE": lambda: f"the {a[1]} takes the {a[0]}'s place",
            "AVOID": lambda: f"nothing goes into {a[0]}",
            "UNKNOWN": lambda: f"something no edit can say ({a[0]!r})",
        }[self.kind]()


def _spoken(name: str) -> str:
    if name in ("alice", "bob", "chad", "dave"):
        return name.capitalize()
    return name if name.startswith("bin_") else name.replace("_", " ")


@dataclass(frozen=True)
class Vocabulary:
    """The names an edit of one problem may use, by role."""

    task: str
    items: tuple[str, ...]
    robots: tuple[str, ...]
    slots: tuple[str, ...]

    @classmethod
    def of(cls, spec: "TaskSpec") -> "Vocabulary":
        return cls(spec.task, tuple(spec.objects), tuple(spec.robots),
                   BIN_SLOTS if spec.task == "grocery" else ())

    def names(self, role: str) -> tuple[str, ...]:
        return {"item": self.items, "robot": self.robots, "slot": self.slots}.get(role, ())

    def kinds(self) -> list[str]:
        """The edit kinds that apply to this task."""
        return [k for k, (_, families) in KINDS.items() if self.task in families]


def parse_edits(text: str, vocabulary: Vocabulary, source: str = "<edits>"
                ) -> tuple[Edit, ...]:
    """The edits of ``text`` (one a line, blank lines skipped); InputError naming the line and
    the word that is not an edit of this problem."""
    edits = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        words = raw.split()
        if not words:
            continue
        kind, args = words[0].upper(), tuple(w.lower() for w in words[1:])
        if kind not in KINDS:
            raise InputError(f"unknown edit {words[0]!r}; the edits are "
                             f"{', '.join(vocabulary.kinds())}", source=source, line=lineno)
        roles, families = KINDS[kind]
        if vocabulary.task not in families:
            raise InputError(f"{kind} is not an edit of a {vocabulary.task} problem",
                             source=source, line=lineno)
        if len(args) != len(roles):
            raise InputError(f"{kind} takes {len(roles)} argument(s) ({', '.join(roles)}), "
                             f"given {len(args)}", source=source, line=lineno)
        for arg, role in zip(args, roles):
            if role == "word":
                if not WORD.match(arg):
                    raise InputError(f"UNKNOWN takes one word, not {arg!r}", source=source,
                                     line=lineno)
            elif arg not in vocabulary.names(role):
                raise InputError(f"{arg!r} is not a {role} of this problem (its {role}s: "
                                 f"{', '.join(vocabulary.names(role))})", source=source,
                                 line=lineno)
        edits.append(Edit(kind, args))
    return tuple(edits)


def format_edits(edits: Iterable[Edit]) -> str:
    return "".join(e.line() + "\n" for e in edits)


# (spec, item, robot) -> why the robot cannot reach the item where it lies, or None
ReachCheck = Callable[["TaskSpec", str, str], Optional[str]]


def apply(problem: "Problem", edits: Iterable[Edit], reaches: ReachCheck | None = None
          ) -> "Problem":
    """The problem changed by ``edits``: a new :class:`Problem` whose spec carries the new
    order and owners and whose PDDL carries the facts; ``problem.edits`` (earlier guidance)
    stay, so :func:`check_solvable` can check every accepted edit together. GuidanceRefused,
    with the reason in one line, for guidance that cannot be followed: an UNKNOWN edit, an
    edit of an item the guidance leaves out, edits that contradict each other, an assignment
    the robot cannot reach (``reaches``: None skips that check), a problem whose scene sgdt
    does not know. Whether the changed problem is solvable is :func:`check_solvable`'s."""
    edits = tuple(dict.fromkeys(edits))  # a repeated edit says nothing more
    unknown = [e for e in edits if e.kind == "UNKNOWN"]
    if unknown:
        raise GuidanceRefused("the guidance asks for something no edit of this problem says ("
                              + ", ".join(repr(e.args[0]) for e in unknown) + ")")
    parsed = problem._parsed  # noqa: SLF001 (a problem read from a file, not from a spec)
    if parsed is not None and not _has_layout(parsed.problem_text):
        raise GuidanceRefused("guidance edits problems that sgdt generated (their '; sgdt-' "
                              "layout lines give the scene); this problem has none")
    spec = problem.spec
    by = {k: [e for e in edits if e.kind == k] for k in _STAGES}
    order, owners = list(spec.order), dict(spec.owners)

    for e in by["OMIT"]:
        item = e.args[0]
        if item not in order:
            raise GuidanceRefused(f"the {item} cannot be left out: it is not in the "
                                  f"{_what(spec)}")
        order.remove(item)
    if not order:
        raise GuidanceRefused(f"the guidance leaves every item out of the {_what(spec)}")

    for e in by["REPLACE"]:
        old, new = e.args
        if old not in order:
            raise GuidanceRefused(f"the {new} cannot take the {old}'s place: the {old} is not "
                                  f"in the {_what(spec)}")
        if new in order:
            raise GuidanceRefused(f"the {new} cannot take the {old}'s place: it is in the "
                                  f"{_what(spec)} already")
        order[order.index(old)] = new
    news, olds = {e.args[1] for e in by["REPLACE"]}, {e.args[0] for e in by["REPLACE"]}
    if news & olds:  # a chain: the one put in is then taken out again
        item = sorted(news & olds)[0]
        raise GuidanceRefused(f"the replacements contradict each other: the {item} both "
                              "comes in and goes out")
    for e in by["OMIT"]:  # a replacement may bring back what the guidance leaves out
        if e.args[0] in order:
            raise GuidanceRefused(f"the guidance both leaves out the {e.args[0]} and uses it")

    firsts = {e.args[0] for e in by["FIRST"]}
    if len(firsts) > 1:
        raise GuidanceRefused(f"the guidance has both {' and '.join(sorted(firsts))} going "
                              "first")
    for robot in firsts:
        if spec.task == "grocery":  # the turns again from that arm, over the items left
            ranked, owners_now = closest_first({i: spec.positions[i] for i in order},
                                               first=robot)
            order, owners = list(ranked), {**owners, **owners_now}

    order = _ordered(order, by["BEFORE"], spec)

    assigned = {e.args[0]: e.args[1] for e in problem.edits if e.kind == "ASSIGN"}
    given: dict[str, str] = {}
    for e in by["ASSIGN"]:
        item, robot = e.args
        if given.get(item, robot) != robot:
            raise GuidanceRefused(f"the guidance gives the {item} to both {given[item]} "
                                  f"and {robot}")
        if item not in order:
            raise GuidanceRefused(f"{robot} cannot take the {item}: it is not in the "
                                  f"{_what(spec)}")
        given[item] = robot
    assigned.update(given)  # later guidance may hand an item to the other arm
    changed = replace(spec, order=tuple(order), owners={**owners, **assigned})
    for robot in firsts:  # the other edits may have put another arm's item first
        if changed.owners[order[0]] != robot:
            raise GuidanceRefused(f"{robot} cannot go first: the {order[0]}, which "
                                  f"{changed.owners[order[0]]} handles, comes first")
    for item, robot in given.items():
        why = reaches(changed, item, robot) if reaches else None
        if why:
            raise GuidanceRefused(f"{robot} cannot take the {item}: {why}")

    placed: dict[str, str] = {}
    for e in by["PLACE"]:
        item, slot = e.args
        if item not in order:
            raise GuidanceRefused(f"the {item} cannot go into {slot}: it is not in the "
                                  f"{_what(spec)}")
        if placed.get(item, slot) != slot:
            raise GuidanceRefused(f"the guidance puts the {item} into both {placed[item]} "
                                  f"and {slot}")
        placed[item] = slot
    taken = [s for s in placed.values() if list(placed.values()).count(s) > 1]
    if taken:
        both = [i for i, s in placed.items() if s == taken[0]]
        raise GuidanceRefused(f"the guidance puts both the {' and the '.join(both)} into "
                              f"{taken[0]}")
    avoided = {e.args[0] for e in by["AVOID"]}
    if avoided & set(placed.values()):
        slot = sorted(avoided & set(placed.values()))[0]
        raise GuidanceRefused(f"the guidance both avoids {slot} and puts an item into it")
    # every accepted edit stays with the problem (constrain and constrain_facts read only the
    # facts' kinds); guidance given during the episode adds to it
    return replace(problem, spec=changed, _parsed=None,
                   edits=tuple(dict.fromkeys(problem.edits + edits)))


def _ordered(order: list[str], befores: list[Edit], spec: "TaskSpec") -> list[str]:
    """``order`` with each BEFORE's first item ahead of its second, the rest as it was (a
    stable topological order); GuidanceRefused naming a cycle of them."""
    for e in befores:
        first, second = e.args
        if first == second:
            raise GuidanceRefused(f"the {first} cannot be placed before itself")
        for item in (first, second):
            if item not in order:
                raise GuidanceRefused(f"the {item} is not in the {_what(spec)}, so it has "
                                      "no place in its order")
    if not befores:
        return order
    ahead = {i: {e.args[0] for e in befores if e.args[1] == i} for i in order}
    out, left = [], list(order)
    while left:
        ready = next((i for i in left if not ahead[i] - set(out)), None)
        if ready is None:  # every item left waits for another: a cycle
            cycle = [e for e in befores if e.args[0] in left and e.args[1] in left]
            raise GuidanceRefused("the order constraints contradict each other: " + "; ".join(
                f"the {e.args[0]} before the {e.args[1]}" for e in cycle))
        out.append(ready)
        left.remove(ready)
    return out


def _what(spec: "TaskSpec") -> str:
    return "recipe" if spec.task == "sandwich" else "packing"


def check_solvable(problem: "Problem", timeout: float = 60.0,
                   edits: Iterable[Edit] = ()) -> int:
    """Fast Downward's optimal length of a changed problem; GuidanceRefused when no plan
    meets the guidance (``the bin has 6 slots``: avoiding one leaves 6 items 5), or when the
    optimal plan still disobeys one of ``edits`` (the independent check of
    :func:`violations`: edits that :func:`apply` let through but that contradict each
    other)."""
    from sgdt.errors import UnsolvableError
    from sgdt.symbolic.solve import solve

    try:
        solution = solve(problem.pddl, "fast-downward-opt", timeout)
    except UnsolvableError:
        raise GuidanceRefused("no plan meets the guidance: " + _why_unsolvable(problem)
                              ) from None
    wrong = violations(solution.plan, edits)
    if wrong:
        raise GuidanceRefused("the edits contradict each other: in the best plan that meets "
                              f"them, {wrong[0]}")
    return solution.length


def _why_unsolvable(problem: "Problem") -> str:
    spec = problem.spec
    avoided = [e.args[0] for e in problem.edits if e.kind == "AVOID"]
    if spec.task == "grocery" and avoided:
        free = len(BIN_SLOTS) - len(set(avoided))
        if free < len(spec.order):
            return (f"avoiding {', '.join(sorted(set(avoided)))} leaves {free} slot(s) for "
                    f"{len(spec.order)} items")
    return "Fast Downward proves the changed problem unsolvable"


_GOAL = re.compile(r"\(\s*:goal\s*\(\s*and\b", re.IGNORECASE)
_INIT = re.compile(r"\(\s*:init\b", re.IGNORECASE)


def constrain(problem_text: str, edits: Iterable[Edit]) -> str:
    """A PDDL problem text with the fact edits (PLACE, OMIT, AVOID, ASSIGN) applied, each by
    :meth:`Edit.constrain`. Idempotent, so the closed loop applies it to every problem it
    perceives (where the slot may be taken already: a PLACE fact that holds stays a goal that
    holds)."""
    for edit in edits:
        problem_text = edit.constrain(problem_text)
    return problem_text


def constrain_facts(facts: Iterable[tuple[str, ...]], edits: Iterable[Edit]
                    ) -> frozenset[tuple[str, ...]]:
    """A state's facts as the guided problem sees them: an avoided slot is not free, an
    assigned item that some arm may pick belongs to the arm it is assigned to. The closed
    loop reads each perceived state so, or it would see the avoided slot free again at every
    look and take it for a disturbance."""
    out = set(facts)
    for e in edits:
        if e.kind == "AVOID":
            out.discard(("slot-free", e.args[0]))
        elif e.kind == "ASSIGN":
            item, robot = e.args
            owned = {f for f in out if f[0] == "belongs-to" and f[1] == item}
            if owned:
                out -= owned
                out.add(("belongs-to", item, robot))
    return frozenset(out)


def _constrain(edit: Edit, text: str) -> str:
    init_at, goal_at = _INIT.search(text), _GOAL.search(text)
    if init_at is None or goal_at is None:
        raise InputError("guidance needs a problem with (:init ...) and (:goal (and ...))")
    head, init, goal = text[:init_at.start()], text[init_at.start():goal_at.start()], \
        text[goal_at.start():]
    if edit.kind == "AVOID":
        init = re.sub(rf"\(\s*slot-free\s+{re.escape(edit.args[0])}\s*\)\s*", "", init,
                      flags=re.IGNORECASE)
    elif edit.kind == "ASSIGN":
        item, robot = edit.args
        init = re.sub(rf"\(\s*belongs-to\s+{re.escape(item)}\s+[^\s()]+\s*\)",
                      f"(belongs-to {item} {robot})", init, flags=re.IGNORECASE)
    elif edit.kind == "PLACE":
        item, slot = (re.escape(a) for a in edit.args)
        if not re.search(rf"\(\s*in\s+{item}\s+{slot}\s*\)", goal, re.IGNORECASE):
            at = _GOAL.search(goal).end()
            goal = goal[:at] + f"\n    (in {edit.args[0]} {edit.args[1]})" + goal[at:]
    elif edit.kind == "OMIT":  # left out: it ends on the table, so a held one is put back
        item = re.escape(edit.args[0])
        if not re.search(rf"\(\s*on-table\s+{item}\s*\)", goal, re.IGNORECASE):
            at = _GOAL.search(goal).end()
            goal = goal[:at] + f"\n    (on-table {edit.args[0]})" + goal[at:]
    return head + init + goal


def violations(plan, edits: Iterable[Edit]) -> list[str]:
    """What in ``plan`` (a :class:`~sgdt.symbolic.plan.Plan` or its steps) disobeys the edits,
    read off the plan's own actions rather than the changed problem: the independent check
    that a plan reaching the simulator follows the guidance. Empty when it does."""
    steps = list(plan)
    puts = [(k, s.args) for k, s in enumerate(steps) if s.action.lower() == "put"]
    picks = [(k, s.args) for k, s in enumerate(steps) if s.action.lower() == "pick"]
    put_at = {args[1]: k for k, args in reversed(puts)}  # an item's last put: where it ends
    out = []
    for e in edits:
        a = e.args
        if e.kind == "PLACE" and not any(args[1:] == a for _, args in puts):
            out.append(f"the {a[0]} is not put into {a[1]}")
        elif e.kind == "AVOID" and any(args[2] == a[0] for _, args in puts):
            out.append(f"an item is put into {a[0]}")
        elif e.kind == "ASSIGN" and any(args[1] == a[0] and args[0] != a[1] for _, args in picks):
            out.append(f"the {a[0]} is picked by another arm than {a[1]}")
        elif e.kind == "FIRST" and puts and puts[0][1][0] != a[0]:
            # the first item placed is that arm's (the other may pick early and wait)
            out.append(f"{puts[0][1][0]} places first, not {a[0]}")
        elif e.kind == "BEFORE" and (a[0] not in put_at or a[1] not in put_at
                                     or put_at[a[0]] > put_at[a[1]]):
            out.append(f"the {a[0]} is not placed before the {a[1]}")
        elif e.kind == "OMIT" and any(args[1] == a[0] for _, args in picks):
            out.append(f"the {a[0]} is used")
        elif e.kind == "REPLACE" and (a[1] not in put_at
                                      or any(args[1] == a[0] for _, args in picks)):
            out.append(f"the {a[1]} does not take the {a[0]}'s place")
    return out
