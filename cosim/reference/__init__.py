"""The monolithic reference simulation: the whole rig as one ODE, integrated by a stiff solver.

- :mod:`.simulation`: :class:`ReferenceSimulation` (build, equilibrium start, the 1 kHz
  discrete controller, the run), :class:`Tolerances`;
- :mod:`.rates`: the system's right-hand side composed of the components' public kernels;
- :mod:`.solvers`: SUNDIALS' CVODE (default) and scipy's Radau, sample to sample.
"""

from .simulation import (
    DIPPER,
    SAMPLE_TIME,
    ReferenceSimulation,
    Tolerances,
    run_reference,
)
from .solvers import INTEGRATORS, SimulationError, cvode_available, default_integrator

__all__ = ["DIPPER", "INTEGRATORS", "SAMPLE_TIME", "ReferenceSimulation", "SimulationError",
           "Tolerances", "cvode_available", "default_integrator", "run_reference"]
