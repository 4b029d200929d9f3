"""``python -m cosim build``: the FMUs and the system files, rebuilt where their inputs changed
(:func:`cosim.core.build.build_all`)."""

from __future__ import annotations

import sys
from pathlib import Path


def add_arguments(sp) -> None:
    """The arguments of ``python -m cosim build``."""
    from .options import parameter_options

    sp.add_argument("--out", type=Path, default=None,
                    help="output folder (default: $BACKHOE_COSIM_BUILD or "
                         "~/.cache/backhoe-cosim/build)")
    sp.add_argument("--force", action="store_true", help="rebuild everything")
    parameter_options(sp)


def command(args) -> int:
    """Build; 0, 1 when the build fails, 2 for unreadable parameters."""
    from ..core.build import BuildError, build_all
    from .options import read_parameters

    parameters = read_parameters(args)
    if parameters is None:
        return 2
    try:
        built = build_all(args.out, force=args.force, parameters=parameters)
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"FMUs and {built.ssp.name} in {built.ssp.parent}")
    return 0
