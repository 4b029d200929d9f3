"""The reference's stiff integrators, advanced from one 1 ms controller sample to the next:
SUNDIALS' CVODE (scikit-sundae) and scipy's Radau IIA."""

from __future__ import annotations

import math

import numpy as np

from .rates import SystemRates


class SimulationError(RuntimeError):
    """A simulation run failed; the message names the run and the time."""


INTEGRATORS = ("cvode", "scipy")
"""The reference's integrators: SUNDIALS' CVODE (BDF, scikit-sundae) or scipy's Radau IIA,
both over :class:`SystemRates`."""


def cvode_available() -> bool:
    """Whether scikit-sundae's CVODE can be imported here."""
    try:
        import sksundae.cvode  # noqa: F401
    except ImportError:
        return False
    return True


def default_integrator() -> str:
    """The integrator a reference run uses by default here: ``cvode`` when scikit-sundae is
    installed, else ``scipy``."""
    return "cvode" if cvode_available() else "scipy"


class Cvode:
    """CVODE (scikit-sundae) from sample to sample.

    The held commands jump at every sample, and a multistep method must not carry its history
    across the jump: CVODE is started afresh at each sample's state with the new commands and
    stopped exactly on the next sample (continued without the restart, it fails within a
    second of the runs on repeated error-test failures). A restart also makes CVODE ask for a
    new Jacobian, which by difference quotients costs one right-hand side per state - ten
    times the cost of the steps themselves. The Jacobian of the state, though, is continuous
    across the samples (the commands are inputs and do not enter it), so the Jacobian
    callback here (:meth:`jacobian`) gives the restart the one of the last samples, as a
    solver that ran on would use it, and computes a fresh one (forward differences, the
    increments of SUNDIALS' ``cvLsDenseDQJac``) when it is older than
    :attr:`max_age` samples or when CVODE asks again within a sample (its Newton iteration
    did not converge). The Jacobian only steers the Newton iteration; the accuracy is the
    error test's (``tests/test_reference.py``: the runs converge as the tolerances tighten).
    """

    #: reuse a Jacobian for restarts over at most this many samples
    max_age = 20

    def __init__(self, rates: SystemRates, rtol: float, atol: np.ndarray, max_steps: int):
        from sksundae.cvode import CVODE

        self.rates = rates
        self.rtol, self.atol = rtol, atol
        self._failure = None
        self._jac = None
        self._jac_sample = -1
        self._sample = 0
        self._asked = -1
        self.stats = {"nfev": 0, "njev": 0, "jacobians": 0, "samples": 0}
        n = rates.n_states
        self._dy = np.empty(n)
        if rates.compiled:
            f = rates
        else:
            def f(y, dy):
                out = [0.0] * n
                rates(y.tolist(), out)
                dy[:] = out
        self._f = f

        def rhs(t, y, yp):
            try:
                f(y, yp)
            except Exception as exc:   # reported by advance() with the time
                self._failure = exc
                yp[:] = math.nan

        def jac(t, y, yp, JJ):
            try:
                JJ[:, :] = self.jacobian(y, yp)
            except Exception as exc:
                self._failure = exc
                JJ[:, :] = math.nan

        self.solver = CVODE(rhs, rtol=rtol, atol=atol, method="BDF", jacfn=jac,
                            max_num_steps=int(max_steps))

    def jacobian(self, y: np.ndarray, f0: np.ndarray) -> np.ndarray:
        """The Jacobian CVODE asked for at ``y`` (``f0`` the derivative there), see the class
        docstring."""
        fresh = (self._jac is None or self._asked == self._sample
                 or self._sample - self._jac_sample >= self.max_age)
        self._asked = self._sample
        if not fresh:
            return self._jac
        n = self.rates.n_states
        y = np.array(y, dtype=float)
        f0 = np.array(f0, dtype=float)
        # cvLsDenseDQJac: sigma_j = max(sqrt(uround) |y_j|, min_inc / ewt_j), with
        # 1/ewt_j = rtol |y_j| + atol_j
        weights = self.rtol * np.abs(y) + self.atol
        sigma = np.maximum(math.sqrt(np.finfo(float).eps) * np.abs(y),
                           1e-3 * np.finfo(float).eps ** 0.5 * weights)
        sigma = np.maximum(sigma, np.finfo(float).tiny)
        J = np.empty((n, n))
        dy = self._dy
        for j in range(n):
            yj = y[j]
            y[j] = yj + sigma[j]
            self._f(y, dy)
            J[:, j] = (dy - f0) / (y[j] - yj)
            y[j] = yj
        self._jac = J
        self._jac_sample = self._sample
        self.stats["jacobians"] += 1
        return J

    def advance(self, t0: float, t1: float, y: np.ndarray) -> np.ndarray:
        self._failure = None
        self.solver.init_step(t0, y)
        res = self.solver.step(t1, tstop=t1)
        self._sample += 1
        self.stats["nfev"] += int(res.nfev)
        self.stats["njev"] += int(res.njev)
        self.stats["samples"] += 1
        if self._failure is not None:
            raise SimulationError(f"the right-hand side failed: {self._failure}")
        if not res.success or res.t != t1:
            raise SimulationError(f"CVODE stopped at t = {res.t:.9g} s: {res.message}")
        y = np.array(res.y, dtype=float)
        if not np.all(np.isfinite(y)):
            raise SimulationError("state became non-finite")
        return y


class Radau:
    """scipy's Radau IIA continued across the samples: the held commands changed, so the
    derivative at the start is re-evaluated; step size, Jacobian and LU factors carry over."""

    def __init__(self, rates: SystemRates, rtol: float, atol: np.ndarray, max_steps: int):
        self.rates = rates
        self.rtol, self.atol, self.max_steps = rtol, atol, max_steps
        self.solver = None
        self.stats = {"nfev": 0, "njev": 0, "nlu": 0}

    def advance(self, t0: float, t1: float, y: np.ndarray) -> np.ndarray:
        from scipy.integrate import Radau

        fun = lambda t, yy: self.rates.evaluate(yy)  # noqa: E731
        solver = self.solver
        if solver is None:
            solver = self.solver = Radau(fun, t0, y, t1, rtol=self.rtol, atol=self.atol,
                                         first_step=1e-5)
        else:
            solver.t_bound = t1
            solver.status = "running"
            solver.f = solver.fun(solver.t, solver.y)
        steps = 0
        while solver.status == "running":
            msg = solver.step()
            steps += 1
            if solver.status == "failed":
                raise SimulationError(f"Radau failed: {msg}")
            if steps > self.max_steps:
                raise SimulationError(f"more than {self.max_steps} steps in one sample (the "
                                      "tolerances cannot be met)")
        self.stats.update(nfev=int(solver.nfev), njev=int(solver.njev), nlu=int(solver.nlu))
        y = solver.y
        if not np.all(np.isfinite(y)):
            raise SimulationError("state became non-finite")
        return y
