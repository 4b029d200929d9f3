"""Microseconds per fmi2SetReal (all inputs), fmi2GetReal (all outputs) and fmi2DoStep of each
FMU, called straight through ctypes as a lean master does, with the Real values kept in the
binary (the default) and with every call entering Python (``BACKHOE_FMU_PYTHON_VALUES=1``).

Run: ``python benchmarks/bench_fmi_calls.py [--build-dir DIR] [--calls N]`` (builds the FMUs
when missing). Prints the best of three repeats. See docs/benchmarks.md ("Values in the
binary").
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fmu_util import Fmu  # noqa: E402

from cosim.core.build import build_all  # noqa: E402

INIT = {
    "HydraulicPowerUnit": {},
    "DipperDrive": {"x": 0.3, "f_hold": -2e4, "u": 10.0},
    "BackhoeMechanics": {"x0_boom": 0.1, "x0_extender": 0.02},
    "Controller": {},
}


def measure(path: Path, fmu_type: str, python_values: bool, calls: int) -> dict[str, float]:
    os.environ["BACKHOE_FMU_PYTHON_VALUES"] = "1" if python_values else "0"
    f = Fmu(path, f"{fmu_type}_bench")
    f.init(**INIT[fmu_type])
    reals = [v for v in f.md.modelVariables if v.type == "Real"]
    ins = [v for v in reals if v.causality == "input"]
    outs = [v for v in reals if v.causality == "output"]
    vr_in = (ctypes.c_uint * len(ins))(*[v.valueReference for v in ins])
    val_in = (ctypes.c_double * len(ins))()
    vr_out = (ctypes.c_uint * len(outs))(*[v.valueReference for v in outs])
    val_out = (ctypes.c_double * len(outs))()
    lib, c = f.fmu.dll, f.fmu.component
    get_real, set_real, do_step = lib.fmi2GetReal, lib.fmi2SetReal, lib.fmi2DoStep
    get_real.argtypes = set_real.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t,
                                             ctypes.c_void_p]
    do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    get_real(c, vr_in, len(ins), val_in)        # the inputs as initialised: valid values
    best = {"set": float("inf"), "get": float("inf"), "step": float("inf")}
    k = 0
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(calls):
            set_real(c, vr_in, len(ins), val_in)
        t1 = time.perf_counter()
        for _ in range(calls):
            get_real(c, vr_out, len(outs), val_out)
        t2 = time.perf_counter()
        for _ in range(calls):
            do_step(c, k * 1e-3, 1e-3, 1)
            k += 1
        t3 = time.perf_counter()
        for key, dt in (("set", t1 - t0), ("get", t2 - t1), ("step", t3 - t2)):
            best[key] = min(best[key], 1e6 * dt / calls)
    f.close()
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build-dir", type=Path, default=None)
    ap.add_argument("--calls", type=int, default=3000)
    args = ap.parse_args()
    built = build_all(args.build_dir, quiet=True)
    print(f"{'us per call':22s} {'set':>6s} {'get':>6s} {'step':>6s}   (values in the binary / "
          "every call in Python)")
    for fmu_type in INIT:
        fast = measure(built[fmu_type], fmu_type, False, args.calls)
        slow = measure(built[fmu_type], fmu_type, True, args.calls)
        print(f"{fmu_type:22s} " + " ".join(f"{fast[k]:6.2f}" for k in ("set", "get", "step"))
              + "   " + " ".join(f"{slow[k]:6.2f}" for k in ("set", "get", "step")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
