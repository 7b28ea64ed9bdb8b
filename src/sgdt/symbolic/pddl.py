"""Loading PDDL domains and problems into unified-planning, with errors that name file and line.

Only the PDDL reader is imported here (not ``unified_planning.shortcuts``, which pulls
every engine in), so ``sgdt validate`` stays cheap to start.
"""

from __future__ import annotations

import re
import sys
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Union

from sgdt.errors import InputError, UnsupportedError
from sgdt.symbolic import sexpr

if TYPE_CHECKING:
    import unified_planning.model as upm

TextOrPath = Union[str, Path]


UP_LOCK = threading.RLock()
"""unified-planning keeps one global environment whose expression manager interns nodes
without a lock: every parse, solve and validation holds this, so threads can share it."""


def quiet_up() -> None:
    """Import unified-planning's engines without ConfigSpace (see sgdt.symbolic._deferred)
    and silence their credits. Every use of unified-planning here starts with a parse or a
    solve, and both call this first: the first environment imports the engines."""
    from unified_planning.environment import get_environment

    from sgdt.symbolic._deferred import import_engines

    import_engines()

    get_environment().credits_stream = None


MAX_TEXT_BYTES = 64 << 20
"""The largest domain, problem or plan sgdt reads; a larger file is refused unread."""


def read_text(source: TextOrPath, what: str = "file") -> tuple[str, str]:
    """Return ``(text, name)`` for a path, ``-`` (standard input) or literal PDDL text.

    A string containing ``(define`` or a newline is taken as text, anything else as a path.
    """
    if isinstance(source, str) and source == "-":
        data = sys.stdin.buffer.read(MAX_TEXT_BYTES + 1)
        if len(data) > MAX_TEXT_BYTES:
            raise InputError(f"{what} on standard input is larger than "
                             f"{MAX_TEXT_BYTES >> 20} MB, the most sgdt reads", source="<stdin>")
        return _decode(data, "<stdin>"), "<stdin>"
    if isinstance(source, str) and ("(define" in source.lower() or "\n" in source):
        return source, f"<{what} text>"
    path = Path(source)
    if not path.exists():
        raise InputError(f"{what} not found", source=str(path))
    if path.is_dir():
        raise InputError(f"{what} is a directory, expected a file", source=str(path))
    try:
        size = path.stat().st_size
        if size > MAX_TEXT_BYTES:
            raise InputError(f"{what} is {size / 2**20:.0f} MB, larger than the "
                             f"{MAX_TEXT_BYTES >> 20} MB sgdt reads", source=str(path))
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror}", source=str(path)) from None
    return _decode(data, str(path)), str(path)


def _decode(data: bytes, name: str) -> str:
    if b"\x00" in data:
        raise InputError("binary data (NUL bytes), expected a text file", source=name)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(f"bytes that are not UTF-8 text at byte {exc.start}", source=name,
                         line=line) from None


@dataclass
class Task:
    """A parsed planning task: the unified-planning problem plus the texts it came from."""

    problem: "upm.Problem"
    domain_text: str
    problem_text: str
    domain_source: str = "<domain>"
    problem_source: str = "<problem>"
    _names: dict = field(default_factory=dict, repr=False)

    @property
    def name(self) -> str:
        return self.problem.name

    def action(self, name: str):
        """The action called ``name`` (case-insensitive), or None."""
        return self._lookup("actions", name)

    def object(self, name: str):
        """The object called ``name`` (case-insensitive), or None."""
        return self._lookup("objects", name)

    def initial_facts(self) -> dict[str, list[tuple[str, ...]]]:
        """The true facts of the initial state: predicate -> argument tuples (unified-planning
        lower-cases every name)."""
        facts: dict[str, list[tuple[str, ...]]] = {}
        for fluent, value in self.problem.explicit_initial_values.items():
            if value.is_true():
                facts.setdefault(fluent.fluent().name, []).append(
                    tuple(str(a) for a in fluent.args))
        return facts

    def goal_facts(self) -> dict[str, list[tuple[str, ...]]]:
        """The atoms the goal's conjunction asks to be true: predicate -> argument tuples."""
        facts: dict[str, list[tuple[str, ...]]] = {}
        todo = list(self.problem.goals)
        while todo:
            goal = todo.pop(0)
            if goal.is_and():
                todo[:0] = list(goal.args)
            elif goal.is_fluent_exp():
                facts.setdefault(goal.fluent().name, []).append(tuple(str(a) for a in goal.args))
        return facts

    def _lookup(self, kind: str, name: str):
        if kind not in self._names:
            items = self.problem.actions if kind == "actions" else self.problem.all_objects
            self._names[kind] = {item.name.lower(): item for item in items}
        return self._names[kind].get(name.lower())


_DOMAIN_NAME = re.compile(r"\(\s*:domain\s+([^\s()]+)\s*\)", re.IGNORECASE)


def problem_domain_name(problem_text: str) -> str | None:
    """The ``(:domain NAME)`` a problem text declares, lower-cased, or None."""
    match = _DOMAIN_NAME.search(problem_text)
    return match.group(1).lower() if match else None


def load_task(domain: TextOrPath | None, problem: TextOrPath) -> Task:
    """Parse a domain and a problem (paths, ``-`` or PDDL text) into a :class:`Task`.

    With ``domain=None`` the domain is the shipped one named by the problem's ``(:domain ...)``.
    """
    problem_text, problem_src = read_text(problem, "problem")
    if domain is None:
        from sgdt.data import domain_path

        name = problem_domain_name(problem_text)
        if name is None:
            raise InputError("problem has no (:domain NAME); pass the domain explicitly",
                             source=problem_src)
        domain = domain_path(name)
    domain_text, domain_src = read_text(domain, "domain")
    return parse_task(domain_text, problem_text, domain_src, problem_src)


def parse_task(domain_text: str, problem_text: str, domain_src: str = "<domain>",
               problem_src: str = "<problem>") -> Task:
    """Parse PDDL texts; every failure becomes an :class:`InputError` naming file and line."""
    with UP_LOCK:
        return _parse_task(domain_text, problem_text, domain_src, problem_src)


def _parse_task(domain_text: str, problem_text: str, domain_src: str, problem_src: str) -> Task:
    from unified_planning.io.pddl_reader import PDDLReader

    quiet_up()
    _check_balance(domain_text, domain_src)
    _check_balance(problem_text, problem_src)
    _check_init_ground(problem_text, problem_src)
    reader = PDDLReader()
    try:
        problem = _read(reader, domain_text, problem_text)
    except InputError:
        raise
    except Exception as exc:  # UP raises many kinds; each becomes a located message
        _explain_problem_failure(reader, domain_text, problem_text, problem_src)
        raise _locate(exc, domain_text, problem_text, domain_src, problem_src) from None
    pddl = Task(problem, domain_text, problem_text, domain_src, problem_src)
    check_problem_names(problem, problem_text, problem_src)
    return pddl


_DOMAINS: "OrderedDict[str, object]" = OrderedDict()
"""Lower-cased domain text -> its pyparsing result, for the last few domains read: a task
family's problems all share one domain, and parsing it is half of every parse (50 ms of
100 ms for an 8-item sandwich). unified-planning only reads the result."""
DOMAINS_KEPT = 8
DOMAIN_CHARS_KEPT = 1 << 20  # a larger domain (a generated one, say) is parsed every time


def _read(reader, domain_text: str, problem_text: str) -> "upm.Problem":
    """``reader.parse_problem_string(domain_text, problem_text)``, with the domain's parse
    reused (caller holds UP_LOCK). The steps are that method's own, in unified-planning 1.3.0
    (pinned); a reader without them is simply asked."""
    from unified_planning.io.utils import parse_string

    pp_domain, pp_problem = (getattr(reader, "_pp_domain", None),
                             getattr(reader, "_pp_problem", None))
    build = getattr(reader, "_parse_problem", None)
    if pp_domain is None or pp_problem is None or build is None:
        return reader.parse_problem_string(domain_text, problem_text)
    domain_str = domain_text.replace("\t", " ").lower()
    domain_res = _DOMAINS.get(domain_str)
    if domain_res is None:
        domain_res = parse_string(pp_domain, domain_str, parse_all=True)
        if len(domain_str) <= DOMAIN_CHARS_KEPT:
            _DOMAINS[domain_str] = domain_res
        while len(_DOMAINS) > DOMAINS_KEPT:
            _DOMAINS.popitem(last=False)
    else:
        _DOMAINS.move_to_end(domain_str)
    problem_str = problem_text.replace("\t", " ").lower()
    problem_res = parse_string(pp_problem, problem_str, parse_all=True)
    return build(domain_res, domain_str, problem_res, problem_str)


def _explain_problem_failure(reader, domain_text: str, problem_text: str, src: str) -> None:
    """When UP rejects a problem, try to say why in our words (raises InputError if we can)."""

    try:
        domain = reader.parse_problem_string(domain_text)
    except Exception:
        return  # the domain itself is broken: UP's located message is the best we have
    forms = [f for f in sexpr.parse(problem_text) if isinstance(f, sexpr.SList)]
    objects_part = sexpr.section(forms[0], ":objects") if forms else None
    declared = {}
    if objects_part is not None:
        pending = []
        items = iter(objects_part.items[1:])
        for tok in items:
            if not isinstance(tok, sexpr.Atom):
                raise InputError("in :objects: expected object names and '- type', found a "
                                 "parenthesised list", source=src, line=tok.line)
            if tok.text == "-":
                type_tok = next(items, None)
                type_name = type_tok.text if isinstance(type_tok, sexpr.Atom) else ""
                if not domain.has_type(type_name):
                    raise InputError(f"in :objects: unknown type {type_name!r}", source=src,
                                     line=tok.line)
                for name in pending:
                    declared[name.lower()] = domain.user_type(type_name)
                pending = []
            else:
                pending.append(tok.text)
        for name in pending:
            declared[name.lower()] = None  # untyped: 'object'
    declared.update({o.name.lower(): o.type for o in domain.all_objects})
    check_problem_names(domain, problem_text, src, declared)


def _check_init_ground(text: str, source: str) -> None:
    """A variable in :init makes UP fail with a bare AssertionError; name it instead."""

    for form in sexpr.parse(text):
        init = sexpr.section(form, ":init") if isinstance(form, sexpr.SList) else None
        stack = list(init.items[1:]) if init else []
        while stack:
            node = stack.pop()
            if isinstance(node, sexpr.SList):
                stack.extend(node.items)
            elif node.text.startswith("?"):
                raise InputError(f"variable {node.text} in :init; the initial state must be "
                                 "ground", source=source, line=node.line)


def _check_balance(text: str, source: str) -> None:
    """Catch truncated files early: UP's message for them names no line."""
    depth, opened_at = 0, []
    for lineno, line in enumerate(text.splitlines(), 1):
        code = line.split(";", 1)[0]
        for ch in code:
            if ch == "(":
                depth += 1
                opened_at.append(lineno)
            elif ch == ")":
                depth -= 1
                if depth < 0:
                    raise InputError("unexpected ')' with no matching '('", source=source,
                                     line=lineno)
                opened_at.pop()
    if depth > 0:
        raise InputError(f"unexpected end of file: {depth} '(' not closed (the outermost "
                         f"opened at line {opened_at[0]}); is the file truncated?",
                         source=source, line=opened_at[-1])
    if not re.search(r"\(\s*define", text, re.IGNORECASE):
        raise InputError("not a PDDL file: no (define ...) found", source=source)


def _locate(exc: Exception, domain_text: str, problem_text: str, domain_src: str,
            problem_src: str) -> InputError:
    message = str(exc).strip() or type(exc).__name__
    lineno = getattr(exc, "lineno", None)
    if lineno is not None and hasattr(exc, "pstr"):  # pyparsing: knows which text it parsed
        # the text it parsed is the problem's if it is the problem text or says it is one
        # (unified-planning may hand pyparsing a rewritten copy of either text)
        is_problem = exc.pstr == problem_text or (
            exc.pstr != domain_text and re.search(r"\(\s*define\s*\(\s*problem\b", exc.pstr,
                                                  re.IGNORECASE))
        source, text = (problem_src, problem_text) if is_problem else (domain_src, domain_text)
        return InputError(f"PDDL syntax error: {getattr(exc, 'msg', message)}", source=source,
                          line=min(lineno, text.count("\n") + 1))
    kind = type(exc).__name__
    if kind in ("UPUnsupportedProblemTypeError", "NotImplementedError"):
        return UnsupportedError(f"unsupported PDDL: {message}", source=domain_src)
    # Unknown names: find the first quoted or bare name UP mentions in one of the texts.
    for token in re.findall(r"[A-Za-z_][\w\-]*", message):
        for text, src in ((problem_text, problem_src), (domain_text, domain_src)):
            line = _line_of(text, token)
            if line and token.lower() not in _COMMON_WORDS:
                return InputError(f"{message}", source=src, line=line)
    return InputError(f"cannot read PDDL ({kind}): {message}", source=problem_src)


_COMMON_WORDS = {"the", "is", "not", "in", "of", "a", "an", "and", "or", "for", "object",
                 "type", "fluent", "name", "defined", "undefined", "found", "problem",
                 "domain", "with", "to", "parameter", "parameters", "action", "expected"}


def _line_of(text: str, token: str) -> int | None:
    pattern = re.compile(rf"(?<![\w\-?]){re.escape(token)}(?![\w\-])", re.IGNORECASE)
    for lineno, line in enumerate(text.splitlines(), 1):
        if pattern.search(line.split(";", 1)[0]):
            return lineno
    return None


def check_problem_names(problem: "upm.Problem", problem_text: str, src: str,
                        objects: dict | None = None) -> None:
    """Check every atom of ``:init`` and ``:goal`` against the domain: predicate, arity, objects
    and types, with line numbers. ``objects`` maps name to type (default: the parsed problem's).
    """

    fluents = {f.name.lower(): f for f in problem.fluents}
    if objects is None:
        objects = {o.name.lower(): o.type for o in problem.all_objects}
    forms = [f for f in sexpr.parse(problem_text) if isinstance(f, sexpr.SList)]
    if not forms:
        raise InputError("no (define (problem ...)) found", source=src)
    define = forms[0]
    for key in (":init", ":goal"):
        part = sexpr.section(define, key)
        if part is None:
            raise InputError(f"problem has no ({key} ...) section", source=src, line=define.line)
        for node in part.items[1:]:
            _check_formula(node, fluents, objects, {}, src, key)


_CONNECTIVES = {"and", "or", "not", "imply"}
_QUANTIFIERS = {"exists", "forall"}


def _check_formula(node, fluents, objects, variables, src, key) -> None:
    if isinstance(node, sexpr.Atom):
        raise InputError(f"in {key}: expected a '(predicate args)' form, found {node.text!r}",
                         source=src, line=node.line)
    head = node.head()
    if head in _CONNECTIVES:
        for child in node.items[1:]:
            _check_formula(child, fluents, objects, variables, src, key)
        return
    if head in _QUANTIFIERS and len(node.items) == 3 and isinstance(node.items[1], sexpr.SList):
        bound = dict(variables)
        for tok in node.items[1].items:
            if isinstance(tok, sexpr.Atom) and tok.text.startswith("?"):
                bound[tok.text.lower()] = None
        _check_formula(node.items[2], fluents, objects, bound, src, key)
        return
    if head == "=" or head.startswith(("<", ">")) or head in ("at", "over"):
        return  # numeric / equality / temporal forms: left to the reader
    if not head:
        raise InputError(f"in {key}: expected a predicate name", source=src, line=node.line)
    fluent = fluents.get(head)
    if fluent is None:
        raise InputError(f"in {key}: unknown predicate {head!r} (the domain declares: "
                         f"{', '.join(sorted(fluents)) or 'none'})", source=src, line=node.line)
    args = node.items[1:]
    if len(args) != fluent.arity:
        raise InputError(f"in {key}: predicate {head!r} takes {fluent.arity} argument(s), "
                         f"given {len(args)}", source=src, line=node.line)
    for arg, param in zip(args, fluent.signature):
        if not isinstance(arg, sexpr.Atom):
            continue  # function terms: left to the reader
        name = arg.text.lower()
        if name.startswith("?"):
            if name not in variables:
                raise InputError(f"in {key}: variable {arg.text} is not bound by a quantifier",
                                 source=src, line=arg.line)
            continue
        if name not in objects:
            raise InputError(f"in {key}: unknown object {arg.text!r} in ({head} ...); it is not "
                             f"declared in :objects or as a domain constant", source=src,
                             line=arg.line)
        obj_type = objects[name]
        if obj_type is not None and not param.type.is_compatible(obj_type):
            raise InputError(f"in {key}: object {arg.text!r} has type {obj_type}, but "
                             f"{head!r} expects {param.type} there", source=src, line=arg.line)
