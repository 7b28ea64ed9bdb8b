"""Evaluation reports that put our numbers beside the paper's.

Table 1, planner accuracy and replans per task and decoding mode (``table1``), and Table 2,
the GCDT's success rate and trajectory length (``table2``). Sits on top of every other layer.
"""
