"""Measured-data diagnosis: what the simulation gets wrong, why, and the extended model.

``read_measured`` (format and quality checks), ``ReplayModel`` (the measured
speed drives the plant, supervisor outputs imposed), ``diagnose`` (candidate
effects fitted, ranked on held-out blocks and by BIC, greedy second effect),
``write_report`` (Markdown, JSON, plots, extended vehicle TOML) and
``synthesize`` (higher-fidelity synthetic data with a hidden effect).
"""

from ems.diagnosis.candidates import CANDIDATES, knobs_for
from ems.diagnosis.fitting import Diagnosis, diagnose
from ems.diagnosis.measured import MeasuredData, parse_measured_text, read_measured
from ems.diagnosis.replay import Knobs, ReplayModel
from ems.diagnosis.synth import parse_effects, synthesize

__all__ = ["CANDIDATES", "Diagnosis", "Knobs", "MeasuredData", "ReplayModel", "diagnose",
           "knobs_for", "parse_effects", "parse_measured_text", "read_measured", "synthesize"]
