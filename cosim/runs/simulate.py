"""One scenario x controller on either engine, in this process."""

from __future__ import annotations

ENGINES = ("cosim", "reference")
"""Simulation engines: the FMU co-simulation (default) and the monolithic reference."""


def simulate(engine: str, scenario: str, controller: str, duration: float | None = None,
             **options):
    """Run one scenario x controller on ``engine`` in this process and return its result.

    ``options`` go to the engine: for ``cosim`` ``ssp``, ``replace``, ``coupling``, and for
    both ``parameters``, ``recorder`` and ``should_stop`` (see :func:`cosim.core.engine.run_cosim`,
    :class:`cosim.reference.ReferenceSimulation`); for ``reference`` ``tighten``, a factor
    that divides every integrator tolerance.
    """
    if engine == "reference":
        from cosim.reference import ReferenceSimulation

        run = {k: options.pop(k) for k in ("recorder", "should_stop") if k in options}
        if "tighten" in options:   # tolerances divided by this factor (cosim.apps.agreement)
            from cosim.reference import Tolerances

            options["tolerances"] = Tolerances().tightened(float(options.pop("tighten")))
        return ReferenceSimulation(scenario, controller, duration=duration, **options).run(**run)
    if engine == "cosim":
        from cosim.core.engine import run_cosim

        return run_cosim(scenario, controller, duration=duration, **options)
    raise ValueError(f"unknown engine {engine!r}; expected one of {', '.join(ENGINES)}")
