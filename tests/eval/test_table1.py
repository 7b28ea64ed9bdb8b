"""Table 1's cells: what counts as accurate, and the split a report records."""

from __future__ import annotations

from sgdt.eval.table1 import _row
from sgdt.planner.loop import Attempt, PlanResult
from sgdt.symbolic.plan import Plan
from sgdt.symbolic.splits import reserved, split_label


def _result(source: str, first_valid: bool, replans: int = 0) -> PlanResult:
    attempts = [Attempt("", first_valid, "", 1.0)] + \
        [Attempt("", True, "", 1.0) for _ in range(replans)]
    return PlanResult(Plan(()), True, 0, source, replans, attempts, 1.0)


def test_a_plan_that_ignores_the_guidance_is_not_accurate():
    results = [_result("llm", True), _result("llm", True), _result("llm", False, 1),
               _result("fallback", False, 5)]
    row = _row("grocery-guided", "free", "default", results, [True, False, True, None])
    # the second is valid and optimal but puts the item elsewhere: not accurate
    assert row["accuracy"] == 50.0
    assert row["first_attempt_accuracy"] == 25.0
    assert row["guidance_followed"] == 100 * 2 / 3
    unguided = _row("grocery", "free", "default", results, [None] * 4)
    assert unguided["accuracy"] == 75.0 and unguided["first_attempt_accuracy"] == 50.0
    assert unguided["guidance_followed"] is None


def test_reports_record_their_split():
    assert split_label(10000) == "test" and split_label(20005) == "validation"
    assert split_label(5) == "train" and split_label(40000) == "none"
    assert reserved(range(10000, 10100)) and reserved(range(20000, 20020))
    assert not reserved(range(10000, 10101))  # beyond the reserved seeds
    assert not reserved(range(0, 10)) and not reserved(range(40000, 40010))
