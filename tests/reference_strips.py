"""An independent reference interpreter of typed STRIPS (negative preconditions, equality,
existential preconditions), written from the PDDL semantics with no unified-planning code,
as the test oracle for sgdt's validator.

Semantics: closed world; a step applies when every literal of its grounded precondition
holds; its effect deletes, then adds (an atom both deleted and added ends up true).
Types are not checked here: the plans under test are already well typed, and an atom of
a typed predicate can only hold for well-typed objects.
"""

from __future__ import annotations

import itertools
import re


def tokens(text):
    text = re.sub(r";[^\n]*", "", text).lower()
    return re.findall(r"\(|\)|[^\s()]+", text)


def read(text):
    toks = tokens(text)
    pos = 0

    def node():
        nonlocal pos
        tok = toks[pos]
        pos += 1
        if tok != "(":
            return tok
        out = []
        while toks[pos] != ")":
            out.append(node())
        pos += 1
        return out

    return node()


def section(form, key):
    for item in form:
        if isinstance(item, list) and item and item[0] == key:
            return item
    return None


def names(typed):
    """Names of a typed list 'a b - t c - u', in order."""
    out, skip = [], False
    for tok in typed:
        if skip:
            skip = False
        elif tok == "-":
            skip = True
        else:
            out.append(tok)
    return out


class Domain:
    def __init__(self, text):
        form = read(text)
        self.actions = {}
        for item in form:
            if isinstance(item, list) and item and item[0] == ":action":
                fields = dict(zip(item[2::2], item[3::2]))
                params = names(fields.get(":parameters", []))
                self.actions[item[1]] = (params, fields.get(":precondition", []),
                                         fields.get(":effect", []))
        consts = section(form, ":constants")
        self.constants = names(consts[1:]) if consts else []


class Problem:
    def __init__(self, text):
        form = read(text)
        self.objects = names(section(form, ":objects")[1:])
        self.init = {tuple(a) for a in section(form, ":init")[1:]}
        self.goal = section(form, ":goal")[1]


def subst(expr, binding):
    if isinstance(expr, str):
        return binding.get(expr, expr)
    return [subst(e, binding) for e in expr]


def holds(expr, state, objects):
    if not expr:
        return True
    head = expr[0]
    if head == "and":
        return all(holds(e, state, objects) for e in expr[1:])
    if head == "not":
        return not holds(expr[1], state, objects)
    if head == "=":
        return expr[1] == expr[2]
    if head == "exists":
        variables = names(expr[1])
        return any(holds(subst(expr[2], dict(zip(variables, combo))), state, objects)
                   for combo in itertools.product(objects, repeat=len(variables)))
    return tuple(expr) in state


def literals(effect):
    if not effect:
        return
    if effect[0] == "and":
        for e in effect[1:]:
            yield from literals(e)
    elif effect[0] == "not":
        yield False, tuple(effect[1])
    else:
        yield True, tuple(effect)


def judge(domain_text, problem_text, plan):
    """(valid, failed_step or None) for ``plan``, a list of (action, args) in lower case."""
    domain, problem = Domain(domain_text), Problem(problem_text)
    objects = problem.objects + domain.constants
    state = set(problem.init)
    for index, (name, args) in enumerate(plan, 1):
        params, pre, eff = domain.actions[name]
        binding = dict(zip(params, args))
        if not holds(subst(pre, binding), state, objects):
            return False, index
        effs = list(literals(subst(eff, binding)))
        state -= {atom for positive, atom in effs if not positive}
        state |= {atom for positive, atom in effs if positive}
    return holds(problem.goal, state, objects), None
