"""The paper's reported numbers, which our reports print beside their own; each constant
names the table, figure or paragraph of the paper's Section IV ("Performance Evaluations") it
is copied from. Success rates are in percent, by the paper's metric: the subgoals reached
within 0.1 of their numeric subgoal over the subgoals in the plan. tests/eval/test_reproduce.py
checks every number against the paper's LaTeX when it lies beside the repository."""

from __future__ import annotations

TABLE1 = {"sandwich-5": {"accuracy": 100.0, "replans": 0.0},
          "sandwich-6": {"accuracy": 100.0, "replans": 0.0},
          "sandwich-8": {"accuracy": 100.0, "replans": 0.0},
          "grocery": {"accuracy": 90.0, "replans": 0.67}}
"""Table I (``tab:pddl_accuracy``, Section IV-A; LLaMA-3.1 8B on an A100): the planner's
accuracy (%) and average replans per task."""

TABLE2 = {"5": {"with": 95.33, "without": 43.08, "length": 54},
          "6": {"with": 92.77, "without": 28.33, "length": 66},
          "8": {"with": 80.70, "without": 29.55, "length": 89}}
"""Table II (``tab:with_without_subgoal``, Section IV-B), by sandwich items: success with and
without subgoals; ``length``: the mean trajectory length with subgoals, from the paragraph
above the table."""

ZERO_SHOT = {"trained_on": [5, 6], "evaluated_on": 8, "success": 72.35}
"""The zero-shot paragraph of Section IV-B: trained on 5- and 6-item sandwiches, evaluated on
8-item ones."""

CHANGED_ITEMS = {"5": {"1": 88.0, "2": 74.0, "3": 52.0},
                 "6": {"1": 88.33, "2": 65.0, "3": 61.67}}
"""Table III (``table:item change``, Section IV-B): success by sandwich items, then by recipe
items changed."""

CROSS_TASK = {
    "sandwich_to_grocery": {"1": 52.5, "5": 60.25, "10": 66.67, "20": 77.78, "30": 80.0,
                            "40": 82.77, "50": 83.89, "60": 78.88, "70": 84.44,
                            "80": 91.10, "90": 86.11, "100": 92.77},
    "grocery_to_sandwich": {"1": 53.33, "5": 55.0, "10": 60.0, "20": 64.17, "30": 65.83,
                            "40": 70.0, "50": 64.17, "60": 73.33, "70": 71.67,
                            "80": 72.0, "90": 74.17, "100": 80.0}}
"""The few-shot cross-task figure (``fig:cross_task``, Section IV-B): success by fine-tuning
samples; blue, pre-trained on sandwich making and fine-tuned on grocery packing; red,
pre-trained on grocery packing and fine-tuned on 5-item sandwich making."""
