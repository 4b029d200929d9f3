"""Microseconds per 1 ms step of each drive and of the power unit, Python and compiled kernels.

Run: ``python benchmarks/bench_hydraulics.py``. Prints the best of five repeats of 5000 steps
(the minimum is the least disturbed by other load on a shared machine), with the Python kernels
and with the compiled ones (components/native.py), timed in turn.
"""

from __future__ import annotations

import math
import timeit

from components import native
from components.drive import ValveCylinder
from components.parameters.hydraulics import BAR
from components.parameters.names import CYLINDERS
from components.power_unit import PowerUnit

N = 5000


def bench_drive(name: str, compiled: bool) -> float:
    d = ValveCylinder(name, native=compiled)
    d.initialize(p_s=200 * BAR, x=0.3, force=-2e4)
    cmds = [40.0 * math.sin(2 * math.pi * 0.5 * k * 1e-3) for k in range(N)]

    def run():
        for u in cmds:
            d.step(u, 200 * BAR, 0.3, 0.01, 1e-3)

    return min(timeit.repeat(run, number=1, repeat=5)) / N * 1e6


def bench_power_unit(compiled: bool) -> float:
    unit = PowerUnit(native=compiled)
    unit.initialize()
    loads = [1e-3 * (1 + math.sin(k * 1e-3)) for k in range(N)]

    def run():
        for q in loads:
            unit.step(q, 1e-3)

    return min(timeit.repeat(run, number=1, repeat=5)) / N * 1e6


def main() -> None:
    modes = (False, True) if native.compiled("hydraulics") is not None else (False,)
    print(native.status())
    print(f"{'us per 1 ms step':<26}" + "".join(f"{'compiled' if m else 'Python':>10}"
                                                for m in modes))
    for name in CYLINDERS:
        d = ValveCylinder(name, native=False)
        label = f"drive {name} ({d.params.valve.name})"
        print(f"{label:<26}" + "".join(f"{bench_drive(name, m):>10.1f}" for m in modes))
    print(f"{'power unit':<26}" + "".join(f"{bench_power_unit(m):>10.1f}" for m in modes))


if __name__ == "__main__":
    main()
