"""The report's interval helpers against published values (Wilson 1927; Newcombe 1998 lists
9/10 -> [0.5958, 0.9821] and 10/10 -> [0.7225, 1])."""

from __future__ import annotations

import math

import pytest

from sgdt.eval.table2 import mean_ci, wilson


@pytest.mark.parametrize("k, n, expected", [
    (9, 10, (0.9, 0.5958, 0.9821)), (10, 10, (1.0, 0.7225, 1.0)), (0, 10, (0.0, 0.0, 0.2775)),
    (81, 100, (0.81, 0.7222, 0.8749))])
def test_wilson_interval(k, n, expected):
    assert wilson(k, n) == pytest.approx(expected, abs=1e-4)


def test_wilson_of_nothing_is_zero():
    assert wilson(0, 0) == (0.0, 0.0, 0.0)


def test_mean_ci_is_the_normal_interval_of_the_mean():
    m, half = mean_ci([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and half == pytest.approx(1.96 * math.sqrt(5 / 3) / 2)
    m, half = mean_ci([7.0])
    assert m == 7.0 and math.isnan(half)


def _column(**extra) -> dict:
    return {"checkpoint": "ck", "use_goals": True, "subgoal_rate": 99.0, "subgoal_rate_ci95": 1.0,
            "success_rate": 80.0, "success_ci95": [70.0, 90.0], "placement_success_rate": 85.0,
            "episodes_with_collisions": 2, "mean_steps": 50.0, "mean_steps_ci95": 2.0, **extra}


def test_the_report_shows_the_contact_check_beside_the_strict_one():
    """Each episode row keeps both placement checks, and the table shows the contact check's
    rate in a column of its own ('-' for a report written before it existed)."""
    from sgdt.eval.table2 import _episode_row, to_markdown

    run = {"success": False, "placement_success": False, "contact_success": True,
           "collisions": {"arm-arm": 0}, "subgoal_rate": 1.0, "steps": 40}
    row = _episode_row(20000, run)
    assert row["placement_success"] is False and row["contact_success"] is True
    report = {"task": "grocery", "items": 6, "episodes": 20, "seeds": [20000, 20019],
              "columns": [_column(contact_success_rate=95.0), _column()]}
    text = to_markdown(report)
    assert "| placement alone | contact check |" in text
    rows = [line for line in text.splitlines() if line.startswith("| `ck`")]
    assert rows[0].split(" | ")[4:6] == ["85.0 %", "95.0 %"]
    assert rows[1].split(" | ")[4:6] == ["85.0 %", "-"]
    assert "looser contact check" in text


def test_an_inverted_return_to_go_report_says_so_and_is_named_for_it(tmp_path):
    from sgdt.eval.table2 import to_markdown, write

    report = {"task": "sandwich", "items": 5, "episodes": 20, "seeds": [20000, 20019],
              "rtg": "inverted", "columns": [_column()]}
    assert "Ablation: the return-to-go token is inverted (α·L minus the rules' token" \
        in to_markdown(report)
    js, md = write(report, tmp_path)
    assert js.name == "gcdt-sandwich-5-rtg-inverted.json" and md.exists()
