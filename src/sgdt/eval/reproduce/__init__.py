"""`sgdt reproduce`: the paper's tables and its few-shot figure from one command.

Every study (``studies``) is a list of jobs run once each by a ``runner.Runner``: a job's result
is a file under DIR/work, so a rerun resumes, and a shipped checkpoint stands in for its training
job when it was trained on the job's very data and config. A run's size is a ``profiles.Profile``
(``smoke``: every path on tiny sizes; ``paper``: the shipped recipes, as committed). ``run``
runs the studies and estimates their time, ``report`` writes report.json, report.md and a
README's generated section, ``plot`` the few-shot figure.
"""

from sgdt.eval.reproduce.profiles import (HELD_OUT, PERTURB, PROFILES, Profile, finetune_steps,
                                          perturb_flags)
from sgdt.eval.reproduce.runner import COST, Job, Runner
from sgdt.eval.reproduce.studies import (RUNNERS, STUDIES, changed_items, choose_observation,
                                         cross_task, table1, table2, zero_shot)
from sgdt.eval.reproduce.plot import plot_cross_task
from sgdt.eval.reproduce.report import README_BEGIN, README_END, to_markdown, update_readme, write
from sgdt.eval.reproduce.run import plan_jobs, reproduce

__all__ = ["COST", "HELD_OUT", "PERTURB", "PROFILES", "README_BEGIN", "README_END", "RUNNERS",
           "STUDIES", "Job", "Profile", "Runner", "changed_items", "choose_observation",
           "cross_task", "finetune_steps", "perturb_flags", "plan_jobs", "plot_cross_task",
           "reproduce", "table1", "table2", "to_markdown", "update_readme", "write", "zero_shot"]
