"""Microseconds per 1 ms step of each drive and of the power unit (pure Python).

Run: ``python benchmarks/bench_hydraulics.py``. Prints the best of five repeats of 5000 steps
(the minimum is the least disturbed by other load on a shared machine).
"""

from __future__ import annotations

import math
import timeit

from components.drive import ValveCylinder
from components.parameters.hydraulics import BAR
from components.parameters.names import CYLINDERS
from components.power_unit import PowerUnit

N = 5000


def bench_drive(name: str) -> float:
    d = ValveCylinder(name)
    d.initialize(p_s=200 * BAR, x=0.3, force=-2e4)
    cmds = [40.0 * math.sin(2 * math.pi * 0.5 * k * 1e-3) for k in range(N)]

    def run():
        for u in cmds:
            d.step(u, 200 * BAR, 0.3, 0.01, 1e-3)

    return min(timeit.repeat(run, number=1, repeat=5)) / N * 1e6


def bench_power_unit() -> float:
    unit = PowerUnit()
    unit.initialize()
    loads = [1e-3 * (1 + math.sin(k * 1e-3)) for k in range(N)]

    def run():
        for q in loads:
            unit.step(q, 1e-3)

    return min(timeit.repeat(run, number=1, repeat=5)) / N * 1e6


def main() -> None:
    print(f"{'model':<26}{'us per 1 ms step':>18}")
    for name in CYLINDERS:
        d = ValveCylinder(name)
        label = f"drive {name} ({d.params.valve.name})"
        print(f"{label:<26}{bench_drive(name):>18.1f}")
    print(f"{'power unit':<26}{bench_power_unit():>18.1f}")


if __name__ == "__main__":
    main()
