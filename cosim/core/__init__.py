"""The co-simulation core: the system, its FMUs and the master that steps them.

- :mod:`.ssp`: the SSP system file, read into typed data and checked (``read_system``), and
  written (``write_ssd``); the FMUs' modelDescriptions (``check_system``).
- :mod:`.fmu_adapter`: one FMU instance behind fmpy's FMU2Slave, with batched value transfer.
- :mod:`.master`: the generic master algorithm (:class:`~.master.Execution`): instantiation,
  initialisation, Gauss-Seidel or Jacobi coupling, multi-rate stepping, events.
- :mod:`.system`: this rig's system: instances, connections, settings and their checks, the
  power bonds.
- :mod:`.engine`: one scenario x controller through the FMUs (``run_cosim``) and the build the
  runs need (``ensure_built``).
- :mod:`.build`, :mod:`.fmucontainer`: the FMUs, the system files, Renault's container
  description.
- :mod:`.results`, :mod:`.plots`: a run's time series (CSV, streaming), its metrics and plot.
- :mod:`.parameters`: parameter files and ``--set`` assignments.
"""
