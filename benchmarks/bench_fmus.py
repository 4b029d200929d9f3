"""Microseconds per doStep of each FMU through fmpy, with one setReal of all inputs before and
one getReal of all outputs after each step (what a master does per FMU per step).

Run: ``python benchmarks/bench_fmus.py [--build-dir DIR]`` (builds the FMUs when missing). Prints
the best of three repeats of 3000 steps, with the Python kernels (``BACKHOE_NATIVE=0`` while the
FMU is initialised) and with the compiled ones, in turn; targets: DipperDrive <= 40 us,
BackhoeMechanics <= 120 us, the others <= 20 us.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fmu_util import Fmu  # noqa: E402

from components.parameters.names import CYLINDERS  # noqa: E402
from cosim.core.build import build_all  # noqa: E402

N = 3000
TARGET = {"DipperDrive": 40.0, "BackhoeMechanics": 120.0}
INIT = {
    "HydraulicPowerUnit": {},
    "DipperDrive": {"x": 0.3, "f_hold": -2e4, "u": 10.0},
    "BackhoeMechanics": {"x0_boom": 0.1, "x0_extender": 0.02},
    "Payload": {"kind": "pallet", "tool_y": -0.8},
    "Trajectory": {"profile": "progressive"},
    "Controller": {"law": "vff-pi-hp", "x_boom": 0.1, "x_dipper": 0.5, "x_extender": 0.02,
                   "x_bucket": 0.3},
}


def bench(path: Path, fmu_type: str, kernels: str) -> float:
    os.environ["BACKHOE_NATIVE"] = kernels   # read when the FMU builds its model
    f = Fmu(path, f"bench_{fmu_type}_{kernels}")
    f.init(**INIT[fmu_type])
    os.environ.pop("BACKHOE_NATIVE")
    ins = [v for v in f.md.modelVariables if v.causality == "input"]
    outs = [v.valueReference for v in f.md.modelVariables if v.causality == "output"]
    in_vrs = [v.valueReference for v in ins]
    values = [float(v.start) if v.start is not None else 0.0 for v in ins]
    if fmu_type == "BackhoeMechanics":
        values = f.get(*[f"f_hold_{c}" for c in CYLINDERS]) + [0.0, 0.0]
    fmu = f.fmu
    best = float("inf")
    k = 0
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(N):
            if in_vrs:
                fmu.setReal(in_vrs, values)
            fmu.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
            fmu.getReal(outs)
            k += 1
        best = min(best, (time.perf_counter() - t0) / N * 1e6)
    f.close()
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--build-dir", type=Path, default=None,
                    help="build folder (default: the package's default build folder)")
    args = ap.parse_args(argv)
    paths = build_all(args.build_dir, quiet=True)
    print(f"{'us per doStep':<22}{'Python':>9}{'compiled':>10}{'target':>8}")
    for fmu_type in INIT:
        us = [bench(paths[fmu_type], fmu_type, k) for k in ("0", "1")]
        print(f"{fmu_type:<22}{us[0]:>9.1f}{us[1]:>10.1f}{TARGET.get(fmu_type, 20.0):>8.0f}")


if __name__ == "__main__":
    main()
