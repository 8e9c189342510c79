"""Forward-dynamic simulation: driver, vehicle speed as a state, the dynamics QSS leaves out.

``simulate_forward(vehicle, cycle, strategy, dt_s=0.01, driver=..., dynamics=...)``
runs the same component models, plant step and supervisor objects as the
quasi-static loop with a speed-tracking driver and the dynamics of
:class:`ForwardDynamics` (genset speed ramp and inertia, APU start-up,
fuel-cell power lag and compressor shutdown); ``compare_forward`` reports
both side by side and decomposes their difference by cause.

The names load on first use, so that ``ems --help`` does not import numba.
"""

_WHERE = {"DriverParams": "params", "ForwardDynamics": "params", "ForwardResult": "simulate",
          "simulate_forward": "simulate", "compare_forward": "compare", "decompose": "compare",
          "seed003_comparison": "compare"}

__all__ = sorted(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        from importlib import import_module
        return getattr(import_module(f"ems.forward.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'ems.forward' has no attribute {name!r}")
