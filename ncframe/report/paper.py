"""The paper's published figures (Table 1, the complexity increases, the step-2 comparison).

Table 1 lives in ``data/paper_table1.csv`` so a reader can check the transcription against
the paper; the few numbers quoted only in the text are constants here, with where they come from.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ..errors import NcframeError
from ..shipped import shipped_path

PAPER_TABLE1 = shipped_path("data/paper_table1.csv")
PAPER_REPEATS = 15
#: C_N of the starting network and the mean increase (percent of it) after steps 1-3 ("Complexified Networks").
PAPER_START_COMPLEXITY = 6.89
PAPER_COMPLEXITY_INCREASE = {1: 15.32, 2: 38.12, 3: 71.16}
#: "after two steps the complexification algorithm is on average 26% better than random algorithm" (Discussion).
PAPER_STEP2_GAIN_PCT = 26.0
PAPER_SIGNIFICANT = {1: False, 2: True, 3: False}  # complexification vs random, t-test at 5 %


def paper_table1(path: Path = PAPER_TABLE1) -> pd.DataFrame:
    """Table 1 as (arm, step, paper_label, min, mean, max, sd).

    Every install ships the file (ncframe/shipped.py), so its absence is a broken install, not an empty column.
    """
    if not path.is_file():
        raise NcframeError(f"the paper's Table 1 ({path}) is missing: this ncframe install is incomplete; "
                           "reinstall it (pip install -e . from the checkout, or pip install . / the wheel)")
    frame = pd.read_csv(path)
    frame["step"] = frame["step"].astype(int)
    return frame


def row_names(labels: pd.Series) -> pd.Series:
    """The name an arm's ``paper_label`` gives for each row label: a growth step's row without " Step k"."""
    return labels.str.replace(r" Step \d+$", "", regex=True)


def paper_row_names() -> list[str]:
    """The names a pipeline arm's ``paper_label`` may give."""
    return list(dict.fromkeys(row_names(paper_table1()["paper_label"])))
