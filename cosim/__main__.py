"""Command line: ``python -m cosim campaign|run ...`` (see ``python -m cosim -h``)."""

from cosim.cli import main

raise SystemExit(main())
