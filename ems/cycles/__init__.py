"""Drive cycles: the bundled library, file readers and the DriveCycle value object.

>>> from ems import cycles
>>> nedc = cycles.load("NEDC")
>>> round(nedc.distance_m / 1000, 2)
11.01
"""

from ems.cycles.drive_cycle import DriveCycle, concatenate
from ems.cycles.io import check_speed_units, parse_csv_text, read_csv, read_qss_mat, write_csv
from ems.cycles.library import available, canonical_name, load

__all__ = [
    "DriveCycle", "available", "canonical_name", "check_speed_units", "concatenate", "load",
    "parse_csv_text", "read_csv", "read_qss_mat", "write_csv",
]
