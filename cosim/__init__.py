"""The co-simulation layer: the FMUs' system and master, the reference, the applications.

- :mod:`cosim.core`: the SSP system, the FMU adapter, the master algorithm, the co-simulation
  engine, the build, the results;
- :mod:`cosim.reference`: the monolithic reference simulation, the rig as one ODE integrated
  by a stiff solver;
- :mod:`cosim.runs`: one run on either engine, many in isolated worker processes, campaigns;
- :mod:`cosim.apps`: the applications, each a command of ``python -m cosim``
  (:mod:`cosim.cli`).

The physics is in :mod:`components`; the FMUs' wrappers in :mod:`fmus`.
"""
