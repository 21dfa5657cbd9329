"""Scoring and reports for MAIL-Bench: eq. 2, the paired bootstrap, the paper's tables, plots,
HTML reports and rollout videos.

Numpy only at import; matplotlib (plots), pyarrow (Parquet), imageio/cv2 (video) and the
simulator load only inside the functions that need them.

Typical use::

    from mail_sdk.scoring import collect_outcomes, score, paired_bootstrap, main_table
    outcomes = collect_outcomes(store.rollouts(), store.suite_info())
    scores = score(outcomes)
    boot = paired_bootstrap(outcomes, n_resamples=10_000, seed=0)
    print(main_table(list(scores.values())).to_markdown())
"""

from .bootstrap import BootstrapResult, Interval, paired_bootstrap
from .scores import (CELL_NAMES, ArmScore, CategoryScore, CoverageWarning, Exclusion, Outcomes,
                     TaskInfo, TaskScore, collect_outcomes, score, score_outcomes)
from .tables import (Table, category_table, ci_table, condition_ci_table, coverage_table,
                     diagnostic_table, excluded_table, ladder_table, main_table, task_table)

__all__ = [
    "CELL_NAMES", "ArmScore", "BootstrapResult", "CategoryScore", "CoverageWarning",
    "Exclusion", "Interval", "Outcomes", "Table", "TaskInfo", "TaskScore", "category_table",
    "ci_table", "collect_outcomes", "condition_ci_table", "coverage_table", "diagnostic_table",
    "excluded_table", "ladder_table", "main_table", "paired_bootstrap", "score",
    "score_outcomes", "task_table",
]
