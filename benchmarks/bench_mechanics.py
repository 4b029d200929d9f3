"""Speed of the arm mechanics: microseconds per 1 ms Arm.step (and the other kernels).

Run: ``python benchmarks/bench_mechanics.py`` (prints; never asserts timings). The arm's step
is timed with the Python kernels and with the compiled ones (components/native.py) in turn.
The arm holds a posture under its gravity forces plus a moving dipper force, so friction
passes through its smooth zone and the cylinders move (about 0.1 m/s), like in the scenarios.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from components.loads import ChainLoad, PalletLoad  # noqa: E402
from components.mechanics import Arm, arm_model, arm_rhs, gravity_cylinder_forces  # noqa: E402
from components.native import compiled as native_compiled  # noqa: E402
from components.native import status as native_status  # noqa: E402
from components.parameters.mechanics import ArmParams  # noqa: E402


def _best_of(fn, n, repeat=5):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(n)
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e6


def main() -> None:
    params = ArmParams()
    x0 = (0.3, 0.5, 0.2, 0.3)
    g = tuple(gravity_cylinder_forces(x0, params))
    forces = [tuple(float(gi) + (2.5e4 * math.sin(2 * math.pi * k / 1000) if i == 1 else 0.0)
                    for i, gi in enumerate(g)) for k in range(1000)]

    def arm_steps(n, native=False):
        arm = Arm(params, x0=x0, native=native)
        for k in range(n):
            arm.step(forces[k % 1000], (0.0, -500.0))

    def arm_steps_unchecked(n, native=False):
        arm = Arm(params, x0=x0, native=native)
        for k in range(n):
            arm.step_unchecked(forces[k % 1000], (0.0, -500.0), 1e-3)

    am = arm_model(params)

    def rhs_calls(n):
        v = (0.01, -0.05, 0.0, 0.02)
        for _ in range(n):
            arm_rhs(x0, v, g, (0.0, 0.0), am)

    def pallet_steps(n):
        load = PalletLoad()
        for k in range(n):
            y = 1.0 + 0.05 * k * 1e-3
            load.force(3.0, y, 0.0, 0.05)
            load.step(1e-3, 3.0, y, 0.0, 0.05)

    def chain_calls(n):
        load = ChainLoad()
        for _ in range(n):
            load.force(3.0, 1.0, 0.0, 0.05)

    print(f"python {sys.version.split()[0]}; {native_status()}")
    for native in (False, True) if native_compiled("mechanics") is not None else (False,):
        what = "compiled" if native else "Python"
        print(f"Arm.step (1 ms, checked), {what:<8}: "
              f"{_best_of(lambda n, m=native: arm_steps(n, m), 3000):7.1f} us/step")
        print(f"Arm.step_unchecked, {what:<8}      : "
              f"{_best_of(lambda n, m=native: arm_steps_unchecked(n, m), 3000):7.1f} us/step")
    print(f"arm_rhs (numpy in/out)          : {_best_of(rhs_calls, 3000):7.1f} us/call")
    print(f"PalletLoad force+step (1 ms)    : {_best_of(pallet_steps, 3000):7.1f} us/step")
    print(f"ChainLoad.force                 : {_best_of(chain_calls, 3000):7.1f} us/call")


if __name__ == "__main__":
    main()
