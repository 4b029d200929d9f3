"""Command-line interface: ``python -m cosim <command>``, one command per application.

Each application of :mod:`cosim.apps` owns its arguments (``add_arguments(parser)``) and its
work (``command(args)``, which returns the exit status); this module only lists them.

Examples
--------
Run the 9 thesis runs (3 scenarios x 3 controllers) through the FMUs on all cores (building
the FMUs first when missing or stale), write time series, plots and ``summary.json`` to
``results/`` and print the table beside Table 8.1::

    python -m cosim campaign --out results
    python -m cosim campaign --engine reference --out results   # the monolithic yardstick

One run, or a subset::

    python -m cosim run --scenario progressive --controller vff-pi-hp --out results
    python -m cosim campaign --scenario abrupt --controller p --controller 3smc
    python -m cosim run --scenario progressive --controller p --replace load=my_chain.fmu
    python -m cosim campaign --set dipper.k_a_scale=0.77 --out results-ka   # a reading
    python -m cosim campaign --params my_machine.toml --out results-mine
    python -m cosim bench --out results                          # real-time factors

Robustness Monte Carlo and parameter sweeps on a Dask cluster (docs/studies.md)::

    python -m cosim study montecarlo --scenario progressive --samples 20 --seed 1
    python -m cosim study sweep --set dipper.k_a_scale=0.7:1.0:4 --controller 3smc
    python -m cosim study montecarlo --scheduler tcp://HOST:8786 --samples 200
    python -m cosim calibrate --link dipper --data steps.csv --fit arm.b_dipper=4e4:1.6e5

Design analyses of Chapters 4-6 (linear model, worst case, Bode/margins, QP plots, workspace),
with the QP trajectories from an existing campaign folder or from fresh runs::

    python -m cosim analyze --out analysis --results results
    python -m cosim analyze --out analysis --drive bucket --no-simulate
"""

from __future__ import annotations

import argparse

from .apps import (
    agreement,
    bench,
    build,
    calibrate,
    campaign,
    convergence,
    identify,
    readings,
    study,
    verify,
)
from .apps.analysis import command as analysis
from .apps.analysis import smc
from .apps.options import check_duration

#: the commands: name, help, the module's argument function and command function
COMMANDS = (
    ("campaign", "run scenarios x controllers in parallel",
     campaign.add_campaign_arguments, campaign.command),
    ("run", "run one scenario with one controller", campaign.add_run_arguments,
     campaign.command),
    ("analyze", "linear design analysis, QP plots and workspace", analysis.add_arguments,
     analysis.command),
    ("readings", "the effect of every reading of the thesis on Table 8.1 (each alternative "
                 "as a campaign)", readings.add_arguments, readings.command),
    ("convergence", "the co-simulation against the reference as the physics step falls from 1 "
                    "to 1/8 ms: differences, coupling energy, orders",
     convergence.add_arguments, convergence.command),
    ("smc", "what the 3SMC law sees in a campaign's runs: the coherence of its signs, the "
            "dipper's ripple; section 7.3.3's filter test", smc.add_arguments, smc.command),
    ("identify", "identify the dipper valve's flow gain on the three P runs, then predict "
                 "VFF-PI-HP and 3SMC with it", identify.add_arguments, identify.command),
    ("agreement", "co-simulation vs reference, judged by the reference's own spread under "
                  "tighter tolerances", agreement.add_arguments, agreement.command),
    ("build", "build the FMUs and BackhoeSystem.ssp (what changed)", build.add_arguments,
     build.command),
    ("bench", "real-time factors: co-simulation, call floor, libcosim, reference",
     bench.add_arguments, bench.command),
    ("verify", "open-loop valve step tests of section 3.2 beside the thesis' Figures "
               "3.8-3.13", verify.add_arguments, verify.command),
    ("study", "Monte Carlo robustness studies and parameter sweeps on a Dask cluster "
              "(docs/studies.md)", study.add_arguments, study.command),
    ("calibrate", "fit friction and mass parameters to measured step responses of one link "
                  "(Appendix C, differential evolution on a Dask cluster)",
     calibrate.add_arguments, calibrate.command),
)


def parser() -> argparse.ArgumentParser:
    """The parser of every command."""
    p = argparse.ArgumentParser(prog="python -m cosim",
                                description="Backhoe servo rig: thesis scenarios and campaigns.")
    sub = p.add_subparsers(dest="command", required=True)
    for name, text, add_arguments, command in COMMANDS:
        sp = sub.add_parser(name, help=text, description=text)
        add_arguments(sp)
        sp.set_defaults(handler=command)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, check ``--duration`` where the command has one, run the command."""
    args = parser().parse_args(argv)
    if not check_duration(args):
        return 2
    return args.handler(args)
