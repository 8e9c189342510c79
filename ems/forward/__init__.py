"""Forward-dynamic simulation: driver, vehicle speed as a state, the dynamics QSS leaves out.

``simulate_forward(vehicle, cycle, strategy, dt_s=0.01, driver=..., dynamics=...)``
runs the same component models, plant step and supervisor objects as the
quasi-static loop with a speed-tracking driver and the dynamics of
:class:`ForwardDynamics` (genset speed ramp and inertia, APU start-up,
fuel-cell power lag and compressor shutdown); ``compare_forward`` reports
both side by side and decomposes their difference by cause.
"""

from ems.forward.params import DriverParams, ForwardDynamics
from ems.forward.simulate import ForwardResult, simulate_forward

__all__ = ["DriverParams", "ForwardDynamics", "ForwardResult", "simulate_forward",
           "compare_forward", "decompose"]


def __getattr__(name):
    if name in ("compare_forward", "decompose"):
        from ems.forward import compare
        return getattr(compare, name)
    raise AttributeError(name)
