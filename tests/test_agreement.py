"""The agreement criterion of cosim/apps/agreement.py on runs of known error (no simulation)."""

import math

import numpy as np
import pytest

from cosim.apps.agreement import MIN_POSITION, MIN_RELATIVE, bounds, judge, spread_of
from cosim.core.results import RunResult

N = 1000


def _run(error, offset=0.0, n=N):
    """A run whose dipper tracks x_ref = 0.3 m with the given error signal (m)."""
    r = RunResult.empty("abrupt", "3smc", "reference", n)
    t = np.arange(n) * 1e-3
    r.data["t"][:] = t
    r.data["x_ref"][:] = 0.3
    x = np.zeros((n, 4))
    x[:, 1] = 0.3 + offset + np.asarray(error)[:n]
    r.data["x"][:] = x
    r.n = n
    return r


def _sine(amplitude):
    return amplitude * np.sin(2 * math.pi * np.arange(N) / 100)


def test_spread_of_three_levels():
    runs = [_run(_sine(1e-3)), _run(_sine(1.1e-3)), _run(_sine(0.95e-3))]
    s = spread_of(runs)
    rms = [1e-3 / math.sqrt(2), 1.1e-3 / math.sqrt(2), 0.95e-3 / math.sqrt(2)]
    assert s["rms"] == pytest.approx(rms, rel=1e-6)
    assert s["rms_spread"] == pytest.approx(0.15, rel=1e-6)   # (1.1 - 0.95) / 1.0
    assert s["peak_spread"] == pytest.approx(0.15, rel=1e-3)
    # largest pairwise position difference: 1.1 vs 0.95 mm amplitude
    assert s["position_spread_m"] == pytest.approx(0.15e-3 / math.sqrt(2), rel=1e-6)


def test_bounds_are_the_larger_of_the_fixed_ones_and_the_spread():
    tight = {"rms_spread": 0.001, "peak_spread": 0.0, "position_spread_m": 1e-6}
    assert bounds(tight) == {"rms": MIN_RELATIVE, "peak": MIN_RELATIVE,
                             "position_m": MIN_POSITION}
    loose = {"rms_spread": 0.2, "peak_spread": 0.3, "position_spread_m": 0.4e-3}
    assert bounds(loose) == {"rms": 0.2, "peak": 0.3, "position_m": 0.4e-3}


def test_judge_passes_within_and_fails_outside_each_bound():
    ref = _run(_sine(1e-3))
    tight = {"rms_spread": 0.0, "peak_spread": 0.0, "position_spread_m": 0.0}
    assert judge(_run(_sine(1.03e-3)), ref, tight)["ok"]          # 3 % < 5 %
    j = judge(_run(_sine(1.06e-3)), ref, tight)                   # 6 % > 5 %
    assert not j["ok"] and j["difference"]["rms"] == pytest.approx(0.06, rel=1e-6)
    # the same 6 % passes when the reference itself spreads by 10 %
    loose = {"rms_spread": 0.10, "peak_spread": 0.10, "position_spread_m": 0.0}
    assert judge(_run(_sine(1.06e-3)), ref, loose)["ok"]
    # equal errors, but the whole path shifted by 0.1 mm: the position bound fails
    j = judge(_run(_sine(1e-3), offset=0.1e-3), ref, loose)
    assert not j["ok"] and j["difference"]["position_m"] == pytest.approx(0.1e-3)


def test_judge_fails_a_shorter_run():
    ref = _run(_sine(1e-3))
    short = _run(_sine(1e-3), n=N - 10)
    spread = {"rms_spread": 1.0, "peak_spread": 1.0, "position_spread_m": 1.0}
    assert not judge(short, ref, spread)["ok"]
