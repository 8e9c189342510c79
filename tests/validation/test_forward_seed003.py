"""Seed 003 sec. 6.6: quasi-static against forward-dynamic on NEDC (series PHEV, SR latch).

Published: forward model 2.531 L/100 km against 1.770 QSS (+43 %), the forward
latch at 95 % of the initial charge (QSS: 90 %), generator ramp 5 rad/s per
step to 480 rad/s, 96 s to full speed. The seed's two models differ in more
than dynamics (its forward model uses constant efficiencies: motor 92 %,
regeneration 75 %, generator 90 %, engine 33 %), so the test checks what our
decomposition finds (docs/validation.md), not the 43 % itself.
"""

import numpy as np
import pytest

from ems.forward import simulate_forward
from ems.forward.compare import seed003_comparison


@pytest.fixture(scope="module")
def comparison():
    # 100 ms: the 1/10/100 ms convergence test bounds the step's effect on
    # consumption at 0.1 %, far below the shares compared here.
    return seed003_comparison(dt_s=0.1)


def test_generator_speed_state_follows_the_published_ramp():
    # Seed 003 sec. 4.2: +5 rad/s per second to 480 rad/s. The latch's
    # command is the same staircase in both loops; in the forward model the
    # speed is a state lagging it, so it must reach 480 rad/s within 2 s of
    # the quasi-static run, and never run ahead of the 5 rad/s-per-second
    # ramp counted from its first start.
    from ems.simulate import simulate
    q = simulate("series_phev", "NEDC", "thermostatic", threshold_fraction=0.95)
    f = simulate_forward("series_phev", "NEDC", "thermostatic", dt_s=0.1,
                         threshold_fraction=0.95)
    w = f.fine["genset_speed_state_rad_s"]
    t = f.fine_time_s[1:]
    t_q = q.time_s[1:][np.flatnonzero(q.signals["apu_speed_rad_s"] >= 480.0 - 1e-6)[0]]
    t_f = t[np.flatnonzero(w >= 480.0 - 1e-6)[0]]
    assert abs(t_f - t_q) < 2.0
    start = t[np.flatnonzero(f.fine["apu_on"] > 0.5)[0]]  # cranking starts
    after = t >= start
    assert np.all(w[after] <= 5.0 * (t[after] - start + 1.0) + 1e-9)


def test_dynamics_explain_a_few_percent_not_43(comparison):
    # Same supervisor (95 %) in both: forward minus QSS is what dynamics,
    # driver and time resolution add. Observed +1 %; the bound 5 % says it is
    # an order of magnitude below the published 43 %.
    assert abs(comparison["dynamics_share_percent"]) < 5.0
    shares = {s["cause"]: s for s in comparison["shares"]}
    assert {"driver", "genset ramp", "genset inertia", "apu start"} <= set(shares)
    # Each dynamic alone moves the consumption by less than the bound too; the
    # interaction (the remainder) is reported, not checked.
    for cause in ("driver", "genset ramp", "genset inertia", "apu start"):
        assert abs(shares[cause]["share_of_qss_percent"]) < 5.0, cause
    assert shares["interaction"]["is_remainder"]


def test_threshold_change_alone_exceeds_the_published_deviation(comparison):
    # Seed 003 Fig. 18: forward 2.531 L/100 km against QSS 1.770, +43.0 %; the
    # report carries those figures as published.
    published = 100 * (2.531 / 1.770 - 1)
    assert comparison["published_percent"] == pytest.approx(published, rel=1e-12)
    # 95 % instead of 90 % of the initial charge fires the latch at 42.75 %
    # SOC instead of 40.5 %: in our model (and in the QSS alone) that more
    # than doubles the NEDC fuel, so the seed's +43 % cannot be read as a
    # dynamics effect.
    assert comparison["threshold_share_percent"] > published
    assert comparison["qss_95"]["apu_on_time_s"] > 2 * comparison["qss_90"]["apu_on_time_s"]
