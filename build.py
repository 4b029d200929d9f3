"""Build the backhoe FMUs and ``BackhoeSystem.ssp``: ``python build.py [--out DIR] [--force]``.

A thin script over :mod:`cosim.core.build` (the same as ``python -m cosim build``); by default the
files go to the build folder every command uses (``$BACKHOE_COSIM_BUILD`` or the user cache,
printed by ``--help``).
"""

from cosim.core.build import main

if __name__ == "__main__":
    raise SystemExit(main())
