"""Command-line options that several applications share: the parameters of a run
(``--params``, ``--set``), the engine and its options, the physics steps, ``--duration``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..runs.simulate import ENGINES


def parameter_options(sp) -> None:
    """``--params FILE`` and ``--set INSTANCE.NAME=VALUE`` (:mod:`cosim.core.parameters`)."""
    sp.add_argument("--params", action="append", default=[], type=Path, metavar="FILE.toml",
                    help="parameter file: [instance] tables of name = value (repeatable; "
                         "docs/model-notes.md lists the settings)")
    sp.add_argument("--set", action="append", default=[], dest="assignments",
                    metavar="INSTANCE.NAME=VALUE",
                    help="change one parameter, e.g. dipper.k_a_scale=0.77 or "
                         "drives.eps_air_scale=2 (repeatable, after --params)")


def read_parameters(args) -> dict | None:
    """The parameters of ``--params``/``--set``; ``None`` (message printed) when unreadable."""
    from ..core.parameters import ParameterFileError, collect

    try:
        return collect(args.params, args.assignments)
    except ParameterFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def engine_option(sp) -> None:
    """``--engine cosim|reference``."""
    sp.add_argument("--engine", choices=ENGINES, default="cosim",
                    help="simulation engine (default: %(default)s)")


def build_dir_option(sp) -> None:
    """``--build-dir``: where the FMUs are built (the default build folder by default)."""
    sp.add_argument("--build-dir", type=Path, default=None,
                    help="build folder of the FMUs (default: $BACKHOE_COSIM_BUILD or "
                         "~/.cache/backhoe-cosim/build)")


def jobs_option(sp) -> None:
    """``--jobs N``: parallel processes."""
    sp.add_argument("--jobs", type=int, default=None, help="parallel processes (default: cores)")


def progress_option(sp) -> None:
    """``--no-progress``."""
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")


def campaigns_options(sp) -> None:
    """The options of an application that runs whole campaigns: ``--duration`` (each
    scenario's length by default), ``--jobs``, ``--build-dir`` and ``--no-progress``."""
    sp.add_argument("--duration", type=float, default=None,
                    help="simulated time in s (default: each scenario's length)")
    jobs_option(sp)
    build_dir_option(sp)
    progress_option(sp)


def run_options(sp) -> None:
    """The options of one run or a campaign on either engine."""
    engine_option(sp)
    sp.add_argument("--integrator", choices=("cvode", "scipy"), default=None,
                    help="reference: SUNDIALS' CVODE (default when scikit-sundae is "
                         "installed) or scipy's Radau")
    sp.add_argument("--ssp", type=Path, default=None,
                    help="system file for cosim (default: BackhoeSystem.ssp of the build "
                         "folder, built when missing or stale)")
    build_dir_option(sp)
    sp.add_argument("--replace", action="append", default=[], metavar="INSTANCE=FMU",
                    help="cosim: run INSTANCE with another FMU (repeatable)")
    sp.add_argument("--coupling", choices=("gauss-seidel", "jacobi"),
                    default="gauss-seidel", help="cosim coupling scheme")
    sp.add_argument("--step", action="append", default=[], metavar="INSTANCE=SECONDS",
                    help="cosim: the own step of INSTANCE, a whole fraction of the 1 ms "
                         "communication step (a group: drives, physics = the drives, power "
                         "unit, load and arm; repeatable)")
    sp.add_argument("--out", type=Path, default=Path("results"),
                    help="output folder (default: %(default)s)")
    sp.add_argument("--duration", type=float, default=None,
                    help="simulated time in s (default: the scenario's length)")
    sp.add_argument("--timeout", type=float, default=None, metavar="SECONDS",
                    help="wall-time limit of each run (default: from the run's length, "
                         "60 s + 3 s per simulated s for cosim, 15 s for the reference)")
    sp.add_argument("--resume", action="store_true",
                    help="keep the complete results of earlier runs with the same "
                         "settings in --out and run only the others")
    parameter_options(sp)


def parse_steps(items: list[str]) -> dict[str, float] | None:
    """``--step INSTANCE=SECONDS`` (groups spread over their instances); ``None`` after naming
    a malformed one."""
    from ..core.system import STEP_GROUPS

    out: dict[str, float] = {}
    for item in items:
        inst, sep, value = item.partition("=")
        try:
            step = float(value)
        except ValueError:
            sep = ""
        if not sep or not inst:
            print(f"error: --step expects INSTANCE=SECONDS, got {item!r}", file=sys.stderr)
            return None
        for name in STEP_GROUPS.get(inst, (inst,)):
            out[name] = step
    return out


def check_duration(args) -> bool:
    """Whether ``args.duration`` (if the command has one) is a valid run length; names it
    otherwise."""
    if getattr(args, "duration", None) is None:
        return True
    from ..core.engine import check_duration as check

    try:
        check(args.duration)
    except ValueError as exc:
        print(f"error: --duration: {exc}", file=sys.stderr)
        return False
    return True
