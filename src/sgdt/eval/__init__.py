"""Evaluation reports that put our numbers beside the paper's.

The paper's own numbers, each with where in the paper it is from (``paper``); Table 1, planner
accuracy and replans per task and decoding mode (``table1``); Table 2, the GCDT's success rate
and trajectory length (``table2``); and every study of the paper in one resumable run
(``reproduce``). Sits on top of every other layer.
"""
