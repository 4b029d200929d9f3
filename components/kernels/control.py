"""Control kernels: the dipper's reference profile (:mod:`components.trajectory`).

The piecewise quintic of eq. 5.1 evaluated at one time, and the Trajectory FMU's compiled step;
``control.pxd`` declares its types for the compiled form (:mod:`components.kernels`).
"""

import math
from array import array


class ProfileTable:
    """A piecewise quintic profile: ``n`` stages starting at ``t0[i]`` with the coefficients
    ``coef[6 i:6 i + 6]`` of eq. 5.1 (in powers of the time since the stage start), covering
    ``[t_start, duration)``; before it ``x_first``, from its end ``x_last`` are held."""

    def __init__(self, t0, coef, t_start, duration, x_first, x_last):
        if len(t0) < 1 or len(coef) != 6 * len(t0):
            raise ValueError(f"ProfileTable: needs 6 coefficients per stage, got {len(coef)} "
                             f"for {len(t0)} stages")
        self.n = len(t0)
        self.t0 = array("d", t0)
        self.coef = array("d", coef)
        self.t_start = t_start
        self.duration = duration
        self.x_first = x_first
        self.x_last = x_last


def profile_at(p, t):
    """``(x, v, a, j)`` of the profile ``p`` at the finite time ``t`` (s): the stage is the
    last one starting at or before ``t`` (a boundary belongs to the later stage)."""
    if t < p.t_start:
        return (p.x_first, 0.0, 0.0, 0.0)
    if t >= p.duration:
        return (p.x_last, 0.0, 0.0, 0.0)
    t0 = p.t0
    lo = 0
    hi = p.n
    while lo < hi:          # bisect_right(t0, t)
        mid = (lo + hi) // 2
        if t < t0[mid]:
            hi = mid
        else:
            lo = mid + 1
    i = lo - 1
    c = p.coef
    k = 6 * i
    c0 = c[k]
    c1 = c[k + 1]
    c2 = c[k + 2]
    c3 = c[k + 3]
    c4 = c[k + 4]
    c5 = c[k + 5]
    tau = t - t0[i]
    x = c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5))))
    v = c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5)))
    a = 2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5))
    j = 6.0 * c3 + tau * (24.0 * c4 + tau * 60.0 * c5)
    return (x, v, a, j)


class ProfileStepper:
    """The Trajectory FMU's step on the FMU binary's array of variable values
    (:mod:`fmus.backhoe_trajectory`; the contract of
    :class:`components.kernels.hydraulics.DriveStepper`): the outputs ``x_ref, v_ref,
    a_ref, j_ref`` at the indices ``outputs`` take the profile at the end of the step,
    ``grid(t) + h`` (the FMU has no inputs). A time that is not finite is declined."""

    def __init__(self, p, values, outputs, grid):
        if len(outputs) != 4:
            raise ValueError(f"ProfileStepper: needs the indices of 4 outputs, got "
                             f"{len(outputs)}")
        self.p = p
        self.values = values
        self.outputs = array("i", outputs)
        self.grid = grid
        self.step_in = 0.0
        self.h = 0.0
        self.t = 0.0
        self.steps = 0

    def step(self, t, h):
        """Take the step from ``t`` of ``h`` on the values (0), or decline it (1)."""
        if h != self.step_in or self.h <= 0.0:
            return 1
        te = self.grid(t) + self.h
        if not math.isfinite(te):
            return 1
        x, v, a, j = profile_at(self.p, te)
        values = self.values
        outputs = self.outputs
        values[outputs[0]] = x
        values[outputs[1]] = v
        values[outputs[2]] = a
        values[outputs[3]] = j
        self.t = t
        self.steps += 1
        return 0
