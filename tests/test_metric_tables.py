"""The metric tables have one home (src/scorecard/simulator/metrics.py) and keep their text: the expected
strings below are what `scorecard eval`, `table1` and `scorecard sim baselines` printed for these
records before the trainer's own formatter was folded into it."""

from __future__ import annotations

import math

from scorecard.simulator.metrics import (
    EpisodeRecord,
    aggregate,
    format_columns,
    format_evaluation,
    format_table,
    outcomes,
    records_from_dicts,
)
from scorecard.trainer.evaluate import count_outcomes, markdown_table, summarize

FIELDS = (
    "episode_id",
    "success",
    "spl",
    "sct",
    "human_collisions",
    "env_collisions",
    "path_length",
    "time_s",
    "steps",
    "min_person_distance",
    "geodesic_start_distance",
    "optimal_time_s",
    "final_geodesic_distance",
    "stopped",
    "truncated",
)
ROWS = [  # two successes, two STOPs away from the goal, a time-out, one success without people
    ("id-0-00000", True, 0.91, 0.62, 0, 0, 6.6, 9.9, 33, 1.25, 6.0, 6.1, 0.21, True, False),
    ("id-0-00001", True, 0.74, 0.48, 2, 1, 10.8, 15.3, 51, 0.32, 8.0, 7.4, 0.18, True, False),
    ("id-0-00002", False, 0.0, 0.0, 1, 0, 4.2, 6.0, 21, 0.41, 9.5, 8.7, 5.3, True, False),
    ("id-0-00003", False, 0.0, 0.0, 5, 3, 61.0, 166.7, 500, 0.05, 11.2, 10.1, 7.9, False, True),
    ("id-0-00004", True, 0.55, 0.37, 0, 2, 7.3, 12.0, 40, math.inf, 4.0, 4.5, 0.05, True, False),
    ("id-0-00005", False, 0.0, 0.0, 0, 0, 2.0, 3.3, 11, 2.0, 7.7, 7.0, 6.6, True, False),
]
RECORDS = [EpisodeRecord(**dict(zip(FIELDS, row))) for row in ROWS]

EVAL = """\
| metric | model@id |
|---|---|
| SR (%) ↑ | 50.00 [18.76, 81.24] |
| SPL (%) ↑ | 36.67 [0.00, 80.48] |
| SCT (%) ↑ | 24.50 [0.00, 53.87] |
| #HC ↓ | 1.33 [0.00, 3.40] |
| #EC ↓ | 1.00 [0.00, 2.33] |
| episodes | 6 |

How the 6 episodes ended: 3 success (50.0%); 2 STOP away from the goal (median 5.9 m left, after 16 decisions); \
1 out of decisions (median progress 3.3 m of 11.2 m, along 61.0 m of path); 0 ended otherwise (a collision, with \
`end_on_collision`). Human contacts per 100 decisions: 1.2 overall, 1.6 in successes; 62% of them in time-outs.
"""

COLUMNS = """\
| metric | a | b |
|---|---|---|
| SR (%) ↑ | 50.00 [18.76, 81.24] | 50.00 [18.76, 81.24] |
| SPL (%) ↑ | 36.67 [0.00, 80.48] | 36.67 [0.00, 80.48] |
| SCT (%) ↑ | 24.50 [0.00, 53.87] | 24.50 [0.00, 53.87] |
| #HC ↓ | n.a. | 1.33 [0.00, 3.40] |
| #EC ↓ | 1.00 [0.00, 2.33] | 1.00 [0.00, 2.33] |
| episodes | 6 | 6 |
"""

BASELINES = """\
| run | n | SR % | SPL % | SCT % | HC | EC |
|---|---|---|---|---|---|---|
| follower@id | 6 | 50.0 [18.8, 81.2] | 36.7 [0.0, 80.5] | 24.5 [0.0, 53.9] | 1.33 [0.00, 3.40] | 1.00 [0.00, 2.33] |
| avoider@id | 3 | 66.7 [20.8, 93.9] | 55.0 [0.0, 100.0] | 36.7 [0.0, 100.0] | 1.00 [0.00, 3.48] | 0.33 [0.00, 1.77] |"""  # noqa: E501  # noqa: E501


def test_eval_text_is_unchanged() -> None:
    assert format_evaluation("model@id", aggregate(RECORDS), outcomes(RECORDS)) == EVAL
    no_crowd = format_evaluation("model@nocrowd", aggregate(RECORDS), outcomes(RECORDS), crowd=False)
    assert "| #HC ↓ | n.a. |" in no_crowd and no_crowd.endswith(EVAL[EVAL.index("\n\nHow") :])


def test_column_tables_are_unchanged_through_the_trainer() -> None:
    # The trainer's tables (eval of memory agents, table1, reproduce, fleet) call the same code
    # on JSON records, as `scorecard eval` writes them.
    rows = [r.to_dict() for r in RECORDS]
    assert records_from_dicts([{**row, "return": 1.0} for row in rows]) == RECORDS  # extra keys dropped
    assert summarize(rows) == aggregate(RECORDS) and count_outcomes(rows) == outcomes(RECORDS)
    assert markdown_table({"a": summarize(rows), "b": summarize(rows)}, blank={"a": {"human_collisions"}}) == COLUMNS
    assert format_columns({"a": aggregate(RECORDS), "b": aggregate(RECORDS)}, {"a": {"human_collisions"}}) == COLUMNS


def test_baselines_table_is_unchanged() -> None:
    assert format_table({"follower@id": aggregate(RECORDS), "avoider@id": aggregate(RECORDS[:3])}) == BASELINES
