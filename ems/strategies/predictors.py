"""Bus-power demand over the MPC horizon: perfect preview and causal predictors.

Every predictor fills ``out[0:H]`` with the DC-bus demand [W] of steps
k .. k+H-1. The demand of step k itself is observed (the supervisor sees
the step's demand before choosing its control); what differs is the
future:

* ``preview``: the cycle's own future demand (the plant's precomputed
  ``demand.bus_power_w``); an upper bound on what prediction can buy.
* ``constant``: the present demand held over the horizon.
* ``exponential``: the present demand decaying toward the running mean of
  past demands with time constant ``tau_s``:
  P(k+j) = m + (P(k) - m) exp(-t_j / tau), m an exponentially weighted mean
  of the past demand (time constant ``mean_tau_s``).

The causal predictors use only observations up to step k.
"""

from __future__ import annotations

import numpy as np

from ems.errors import EmsInputError

PREDICTORS = ("preview", "constant", "exponential")


class DemandPredictor:
    """Demand over the horizon from the present and past observations.

    Parameters
    ----------
    kind : {"preview", "constant", "exponential"}
    tau_s : float
        Decay time constant of the present demand toward the mean [s]
        (``exponential``).
    mean_tau_s : float
        Time constant of the running mean of past demand [s] (``exponential``).
    """

    def __init__(self, kind="exponential", tau_s=10.0, mean_tau_s=60.0):
        if kind not in PREDICTORS:
            raise EmsInputError(f"predictor must be one of {', '.join(PREDICTORS)}, got "
                                f"{kind!r}", parameter="predictor")
        if tau_s <= 0 or mean_tau_s <= 0:
            raise EmsInputError("predictor time constants must be positive",
                                parameter="predictor_tau_s")
        self.kind = kind
        self.tau_s = float(tau_s)
        self.mean_tau_s = float(mean_tau_s)
        self.future = None
        self.mean_w = 0.0
        self.started = False

    def reset(self, plant):
        """Start a run; only ``preview`` reads the plant's future demand."""
        self.future = plant.demand.bus_power_w if self.kind == "preview" else None
        self.mean_w = 0.0
        self.started = False

    def predict(self, k, bus_power_w, dt_s, out):
        """Fill ``out`` (length H) with the demand of steps k .. k+H-1 [W].

        Parameters
        ----------
        k : int
            Present step.
        bus_power_w : float
            Observed demand of step k [W].
        dt_s : ndarray (H,)
            Step lengths over the horizon [s].
        out : ndarray (H,)
        """
        h = out.size
        if self.kind == "preview":
            seg = self.future[k:k + h]
            out[:seg.size] = seg
            # Past the end of the cycle: hold the last demand (the horizon
            # is truncated by a zero weight there, see MPC).
            out[seg.size:] = seg[-1] if seg.size else bus_power_w
            return out
        if self.kind == "constant":
            out[:] = bus_power_w
            return out
        if not self.started:
            self.mean_w = bus_power_w
            self.started = True
        else:
            a = 1.0 - np.exp(-float(dt_s[0]) / self.mean_tau_s)
            self.mean_w += a * (bus_power_w - self.mean_w)
        t = np.concatenate(([0.0], np.cumsum(dt_s[:-1])))
        out[:] = self.mean_w + (bus_power_w - self.mean_w) * np.exp(-t / self.tau_s)
        return out
