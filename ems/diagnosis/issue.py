"""The data-quality finding of a measured log (:class:`Issue`).

Its own module so that the reader (:mod:`ems.diagnosis.measured`) and the
whole-column checks (:mod:`ems.diagnosis.data_checks`) both report in it
without importing each other; ``ems.diagnosis.measured.Issue`` still works.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Issue:
    """One data-quality finding.

    Attributes
    ----------
    kind : str
        ``unsorted``, ``duplicate``, ``irregular``, ``gap``, ``non_numeric``,
        ``missing``, ``out_of_range``, ``spike``, ``stuck``, ``broken_sensor``,
        ``ignored_column``, ``negative_speed``.
    column : str
        Column concerned ('' for the whole file).
    count : int
        Samples (or rows) concerned.
    first_time_s : float
        Where it starts [s] (NaN if not applicable).
    message : str
        What was found and what the reader did about it.
    """

    kind: str
    column: str
    count: int
    first_time_s: float
    message: str

    def as_dict(self) -> dict:
        return {"kind": self.kind, "column": self.column, "count": self.count,
                "first_time_s": None if not np.isfinite(self.first_time_s) else
                self.first_time_s, "message": self.message}
