"""Writing results: time-series CSV with units in the column names."""

from __future__ import annotations

import csv
from pathlib import Path


def write_timeseries_csv(result, path) -> Path:
    """Write a :class:`~ems.simulate.Result`'s step signals and SOC as CSV.

    One row per step (the interval ending at ``time_s``); ``soc`` is the SOC
    at the end of the step. The header carries the run's names as
    ``#`` lines.
    """
    path = Path(path)
    names = list(result.signals)
    with path.open("w", newline="") as fh:
        fh.write(f"# vehicle: {result.vehicle}\n# cycle: {result.cycle}\n"
                 f"# strategy: {result.strategy}\n")
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(["time_s", "soc"] + names)
        for k in range(result.time_s.size - 1):
            writer.writerow([f"{result.time_s[k + 1]:.10g}", f"{result.soc[k + 1]:.10g}"]
                            + [f"{result.signals[n][k]:.10g}" for n in names])
    return path
