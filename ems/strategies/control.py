"""The control vector shared by the compiled supervisors."""

from numba import njit


@njit(cache=True, error_model="numpy", inline="always")
def set_control(u, mode, a, b):
    """Write the control (mode, a, b) into ``u`` (see :mod:`ems.powertrains.plant`)."""
    u[0] = mode
    u[1] = a
    u[2] = b
