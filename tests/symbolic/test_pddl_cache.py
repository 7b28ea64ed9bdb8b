"""A domain's parse is kept for the next problem of that domain: every problem reads exactly as
unified-planning's own reader reads it, and a changed domain is parsed anew."""

from __future__ import annotations

from unified_planning.io.pddl_reader import PDDLReader

from sgdt.data import domain_path
from sgdt.symbolic import pddl
from sgdt.symbolic.problems import generate


def _up(domain: str, problem: str) -> str:
    return str(PDDLReader().parse_problem_string(domain, problem))


def test_problems_of_a_kept_domain_read_as_unified_planning_reads_them():
    for family, kw in (("sandwich", {"items": 5}), ("sandwich", {"items": 8}), ("grocery", {})):
        kept = None
        for seed in (1, 2):  # the second problem of a domain reuses its parse
            spec = generate(family, seed=seed, **kw)
            domain = domain_path(spec.domain).read_text()
            task = pddl.parse_task(domain, spec.to_pddl())
            assert kept is None or pddl._DOMAINS[domain.lower()] is kept
            kept = pddl._DOMAINS[domain.lower()]
            assert str(task.problem) == _up(domain, spec.to_pddl())


def test_a_changed_domain_is_parsed_anew_and_few_are_kept():
    spec = generate("sandwich", items=5, seed=3)
    domain = domain_path(spec.domain).read_text()
    pddl.parse_task(domain, spec.to_pddl())
    # one more predicate: the problem read with this domain has it
    changed = domain.replace("(:predicates", "(:predicates (polished ?x - food)", 1)
    task = pddl.parse_task(changed, spec.to_pddl())
    assert "polished" in {f.name for f in task.problem.fluents}
    assert "polished" not in {f.name for f in pddl.parse_task(domain, spec.to_pddl())
                              .problem.fluents}
    for k in range(pddl.DOMAINS_KEPT + 3):
        pddl.parse_task(domain + f"\n; copy {k}\n", spec.to_pddl())
    assert len(pddl._DOMAINS) == pddl.DOMAINS_KEPT
    large = domain + ";" * pddl.DOMAIN_CHARS_KEPT + "\n"  # read, but not kept
    assert pddl.parse_task(large, spec.to_pddl()).problem.name == spec.name
    assert large.lower() not in pddl._DOMAINS
