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
