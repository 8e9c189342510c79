"""Bundled cycles against their official figures.

Tolerances, and why:
* duration: exact, since all files are 1 Hz traces of whole-second schedules.
  The Artemis figures (André 2004) count samples (993/1082/1068), one more
  than first-to-last time for rural and motorway, hence 1 s there.
* distance: 0.5 %. Published distances are rounded to 3-4 significant digits
  (UDDS "7.45 mi", FTP-75 "11.04 mi"), and for ECE-15 the regulation's
  theoretical 1.013 km comes from its own rounding of ramp distances; the
  1 Hz trapezoid integration of a piecewise-linear trace is exact.
* maximum speed: 0.15 km/h, the precision of schedules given to 0.1 mph.
* mean speed: 1 %: the official mean of US06 (48.4 mph) uses the 596 s
  driving time, not the 600 s schedule.
"""

import numpy as np
import pytest

from ems import cycles

# name: (duration_s, distance_km, max_kmh, mean_kmh, source)
OFFICIAL = {
    "ECE15": (195, 1.013, 50.0, 18.7, "UNECE R83 Annex 4a App. 1 Table 1"),
    "EUDC": (400, 6.955, 120.0, 62.6, "UNECE R83 Annex 4a App. 1 Table 2"),
    "NEDC": (1180, 11.007, 120.0, 33.6, "UNECE R83: 4 x 1.013 km + 6.955 km"),
    "UDDS": (1369, 11.99, 91.25, 31.5, "US EPA 40 CFR 86 App. I (a): 7.45 mi, 56.7 mph"),
    "FTP75": (1874, 17.77, 91.25, 34.1, "US EPA FTP-75: 11.04 mi, 1874 s without soak"),
    "HWFET": (765, 16.51, 96.4, 77.7, "US EPA 40 CFR 600 App. I: 10.26 mi, 59.9 mph"),
    "US06": (600, 12.89, 129.2, 77.9, "US EPA 40 CFR 86 App. I (g): 8.01 mi, 80.3 mph"),
    "WLTC3b": (1800, 23.266, 131.3, 46.5, "UN GTR 15 Annex 1, class 3b: 23 266 m"),
    "ARTEMIS_URBAN": (993, 4.87, 57.7, 17.7, "André 2004, Sci. Total Environ. 334"),
    "ARTEMIS_RURAL": (1082, 17.27, 111.5, 57.5, "André 2004"),
    "ARTEMIS_MOTORWAY": (1068, 28.74, 131.8, 96.9, "André 2004, motorway 130 variant"),
    "AGV": (2268, None, 27.0, None, "seed 000 section 2.1: 2268 s, 7.5 m/s"),
}


def test_every_bundled_cycle_has_an_official_figure():
    assert set(cycles.available()) == set(OFFICIAL)


@pytest.mark.parametrize("name", sorted(OFFICIAL))
def test_cycle_against_official_figures(name):
    duration, distance, vmax, vmean, source = OFFICIAL[name]
    c = cycles.load(name)
    tol_t = 1 if name.startswith("ARTEMIS") else 0
    assert abs(c.duration_s - duration) <= tol_t, source
    assert c.max_speed_mps * 3.6 == pytest.approx(vmax, abs=0.15), source
    if distance is not None:
        assert c.distance_m / 1000 == pytest.approx(distance, rel=0.005), source
    if vmean is not None:
        assert c.mean_speed_mps * 3.6 == pytest.approx(vmean, rel=0.01), source


@pytest.mark.parametrize("ours, qss_file, shift_s, atol_kmh", [
    # The QSS NEDC_MAN trace follows the regulation table with 40 s of idle
    # ahead, but starts the final EUDC deceleration one second later (11 s at
    # 120 km/h where the table has 10 s): one sample of the steepest ramp,
    # 1.39 m/s^2 = 5 km/h per second, is the largest difference.
    ("NEDC", "Europe_NEDC_MAN.csv", 40, 5.01),
    ("WLTC3b", "Europe_WLTC.csv", 0, 1e-3),
    # QSS FTP-75 rounds to 0.1 km/h and differs at six samples by <= 0.9 km/h.
    ("FTP75", "USA_FTP_75.csv", 1, 0.9),
])
def test_against_qss_toolbox_traces(qss_dir, ours, qss_file, shift_s, atol_kmh):
    qss = cycles.read_csv(qss_dir / "cycles" / qss_file)
    mine = cycles.load(ours)
    t = mine.time_s + shift_s
    inside = (t >= qss.time_s[0]) & (t <= qss.time_s[-1])
    theirs = np.interp(t[inside], qss.time_s, qss.speed_mps)
    assert np.max(np.abs(theirs - mine.speed_mps[inside])) * 3.6 <= atol_kmh
    assert qss.distance_m == pytest.approx(mine.distance_m, rel=0.01)
