"""The calibration rows of a dataset (:mod:`crt_core.experiments.calibration`) as a table, beside the paper's
ORT and CRT rows of Table II (real PFN-PIC), read from :mod:`crt_core.report.tables.paper_numbers`."""
from __future__ import annotations

import pandas as pd

from crt_core.experiments.calibration import CALIBRATION_METRICS, Calibration
from crt_core.report.tables.paper_numbers import PAPER_TABLE_II

PAPER_ROWS = ("ort", "crt")     # printed beside ours (the paper's Table II)


def calibration_table(cal: Calibration) -> pd.DataFrame:
    """Our rows, then the paper's ORT and CRT rows (Table II means, real PFN-PIC)."""
    data = {f"ours: {name}": row for name, row in cal.rows.items()}
    for m in PAPER_ROWS:
        data[f"paper: {m.upper()} (real PFN-PIC)"] = {k: PAPER_TABLE_II[m][k][0] for k in CALIBRATION_METRICS}
    frame = pd.DataFrame(data).T[list(CALIBRATION_METRICS)]
    frame.index.name = "row"
    return frame
