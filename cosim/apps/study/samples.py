"""The samples of a study: the parameters' distributions (:class:`Distribution`,
:func:`default_distributions`), Monte Carlo draws of them (:func:`monte_carlo_samples`), the
axes of a sweep (:func:`sweep_samples`) and a sample's parameter overrides
(:func:`sample_overrides`)."""

from __future__ import annotations

import itertools
import math
import re
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

KINDS = ("uniform", "normal", "lognormal", "fixed")


class StudyError(ValueError):
    """A study cannot start: the message names the option or value."""


# ---------------------------------------------------------------------- distributions
@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution: ``target`` is ``INSTANCE.NAME`` (or ``drives.NAME``).

    ``uniform``: ``a`` to ``b``; ``normal``: mean ``a``, standard deviation ``b``;
    ``lognormal``: median ``a``, standard deviation ``b`` of the natural logarithm; ``fixed``:
    ``a``. Draws outside the setting's admissible range are clipped to it. ``loads``: the
    scenario loads the parameter acts on (empty: all), so that e.g. the pallet mass is varied
    in the abrupt scenario only.
    """

    target: str
    kind: str
    a: float
    b: float = math.nan
    source: str = ""
    loads: tuple[str, ...] = ()

    def __post_init__(self):
        if self.kind not in KINDS:
            raise StudyError(f"{self.target}: unknown distribution {self.kind!r}; expected one "
                             f"of {', '.join(KINDS)}")
        if not all(math.isfinite(v) for v in (self.a, *(() if self.kind == "fixed"
                                                        else (self.b,)))):
            raise StudyError(f"{self.target}: {self.kind} needs finite numbers")
        if self.kind == "uniform" and not self.b > self.a:
            raise StudyError(f"{self.target}: uniform:LOW:HIGH needs HIGH > LOW")
        if self.kind in ("normal", "lognormal") and not self.b >= 0:
            raise StudyError(f"{self.target}: {self.kind} needs a spread >= 0")
        if self.kind == "lognormal" and not self.a > 0:
            raise StudyError(f"{self.target}: lognormal:MEDIAN:SIGMA needs MEDIAN > 0")

    def describe(self) -> str:
        if self.kind == "uniform":
            return f"uniform {self.a:g} to {self.b:g}"
        if self.kind == "normal":
            return f"normal, mean {self.a:g}, sd {self.b:g}"
        if self.kind == "lognormal":
            return f"log-normal, median {self.a:g}, sd of ln {self.b:g}"
        return f"fixed {self.a:g}"

    def quantiles(self, u: np.ndarray) -> np.ndarray:
        """The values at the probabilities ``u`` (inverse distribution function)."""
        from scipy.special import ndtri

        if self.kind == "uniform":
            return self.a + (self.b - self.a) * u
        if self.kind == "normal":
            return self.a + self.b * ndtri(u)
        if self.kind == "lognormal":
            return self.a * np.exp(self.b * ndtri(u))
        return np.full(len(u), float(self.a))

    def sample(self, n: int, seed: int) -> np.ndarray:
        """``n`` draws. Each parameter has a random stream of its own, keyed by ``seed`` and its
        name: adding or removing another parameter does not change this one's draws."""
        stream = np.random.SeedSequence(int(seed), spawn_key=(zlib.crc32(self.target.encode()),))
        u = np.random.default_rng(stream).random(n)
        return clip_to_setting(self.target, self.quantiles(u))


_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"


def parse_distribution(text: str) -> Distribution:
    """``INSTANCE.NAME=KIND:A[:B]`` (e.g. ``drives.eps_air_scale=lognormal:1:0.5``)."""
    target, sep, spec = text.partition("=")
    parts = spec.split(":")
    if not sep or "." not in target or not parts or parts[0] not in KINDS:
        raise StudyError(f"--dist expects INSTANCE.NAME=KIND:A[:B] with KIND one of "
                         f"{', '.join(KINDS)}, got {text!r}")
    want = 2 if parts[0] == "fixed" else 3
    if len(parts) != want or not all(re.fullmatch(_NUM, p.strip()) for p in parts[1:]):
        raise StudyError(f"--dist {text!r}: {parts[0]} takes {want - 1} number(s)")
    nums = [float(p) for p in parts[1:]]
    return Distribution(target.strip(), parts[0], *nums)


def _setting(target: str):
    from cosim.core.system import GROUPS, SETTINGS

    inst, _, name = target.partition(".")
    inst = GROUPS[inst][0] if inst in GROUPS else inst
    return SETTINGS.get(inst, {}).get(name)


def clip_to_setting(target: str, values: np.ndarray) -> np.ndarray:
    """``values`` clipped to the admissible range of the setting ``target`` (if it is one)."""
    s = _setting(target)
    if s is None or s.kind == "String":
        return values
    lo = s.low if s.low is not None else -np.inf
    if s.positive:
        lo = max(lo, np.finfo(float).tiny)
    hi = s.high if s.high is not None else np.inf
    return np.clip(values, lo, hi)


def default_distributions() -> tuple[Distribution, ...]:
    """The default uncertainty of a robustness study (docs/studies.md gives the arguments)."""
    def pm(target: str, frac: float, source: str, loads=()) -> Distribution:
        v = float(_setting(target).default)
        return Distribution(target, "uniform", v * (1 - frac), v * (1 + frac), source, loads)

    fitted = ("Appendix C fit (Table C.5); Table C.2 searched +-50 % (friction) and +-15 % "
              "(m2): +-15 % is a choice, no confidence interval is printed")
    return (
        Distribution("drives.eps_air_scale", "lognormal", 1.0, 0.5,
                     "air content of Tables 3.1-3.4 (eqs. 2.43-2.45): not measured, a factor "
                     "of about e^(+-1) at 2 sigma"),
        Distribution("drives.beta_fluid", "uniform", 0.8e9, 1.2e9,
                     "pure-oil bulk modulus, 1 GPa (section 2.3.1) +-20 % (oil grade and "
                     "temperature)"),
        pm("arm.b_dipper", 0.15, fitted),
        pm("arm.fs_dipper", 0.15, fitted),
        pm("arm.mass_dipper", 0.15, fitted),
        pm("load.chain_density", 0.10, "chain of section 5.1.2, +-10 %", ("chain",)),
        Distribution("load.pallet_mass", "normal", 250.0, 12.5,
                     "pallet of section 5.1.3, 250 kg, sd 5 %", ("pallet",)),
        Distribution("hpu.p_cmd", "normal", 200e5, 5e5,
                     "supply pressure 200 bar (eq. 2.49), sd 5 bar (compensator setting)"),
        Distribution("dipper.k_a_scale", "uniform", 0.77, 1.0,
                     "dipper valve gain between the data sheet (1) and the gain the thesis' "
                     "feed-forward implies (0.77, eqs. 6.14-6.17)"),
        Distribution("ctrl.position_resolution", "uniform", 0.05e-3, 0.15e-3,
                     "position sensor resolution 0.1 mm (section 7.3.3) +-50 %"),
    )


# ---------------------------------------------------------------------- samples
@dataclass(frozen=True)
class Sample:
    """One sample: its index, its tag (the runs' file stem) and ``{target: value}``."""

    index: int
    values: dict

    @property
    def tag(self) -> str:
        return f"s{self.index:04d}"


def monte_carlo_samples(distributions: Sequence[Distribution], n: int,
                        seed: int) -> list[Sample]:
    """``n`` samples of ``distributions`` (each parameter its own stream, see
    :meth:`Distribution.sample`); the same ``seed`` gives the same samples."""
    if not (isinstance(n, int) and n >= 1):
        raise StudyError(f"--samples must be a whole number >= 1, got {n!r}")
    draws = {d.target: d.sample(n, seed) for d in distributions}
    return [Sample(i, {t: float(v[i]) for t, v in draws.items()}) for i in range(n)]


@dataclass(frozen=True)
class Axis:
    """A swept parameter: ``target`` from ``start`` to ``stop`` in ``n`` points."""

    target: str
    start: float
    stop: float
    n: int = 0


_AXIS = re.compile(rf"^\s*({_NUM})\s*:\s*({_NUM})\s*(?::\s*(\d+)\s*)?$")


def split_sweep_assignments(assignments: Iterable[str]) -> tuple[list[Axis], list[str]]:
    """``--set`` items of a sweep: ``NAME=START:STOP:N`` (or ``START:STOP`` with ``--lhs``)
    are axes, the others fixed assignments (:func:`cosim.core.parameters.parse_assignment`)."""
    axes, fixed = [], []
    for item in assignments:
        target, sep, value = item.partition("=")
        m = _AXIS.match(value) if sep else None
        if m is None:
            fixed.append(item)
            continue
        n = int(m.group(3)) if m.group(3) else 0
        axes.append(Axis(target.strip(), float(m.group(1)), float(m.group(2)), n))
    return axes, fixed


def sweep_samples(axes: Sequence[Axis], lhs: int | None = None, seed: int = 0) -> list[Sample]:
    """Full factorial of ``axes`` (each ``n`` points, ends included), or ``lhs`` points of a
    Latin hypercube over their ranges (scrambled, ``seed``)."""
    if not axes:
        raise StudyError("a sweep needs at least one --set NAME=START:STOP:N")
    names = [a.target for a in axes]
    if len(set(names)) != len(names):
        raise StudyError("a swept parameter is given twice")
    if lhs is not None:
        if not (isinstance(lhs, int) and lhs >= 1):
            raise StudyError(f"--lhs must be a whole number >= 1, got {lhs!r}")
        from scipy.stats import qmc

        u = qmc.LatinHypercube(d=len(axes), seed=int(seed)).random(lhs)
        points = [[a.start + (a.stop - a.start) * u[i, j] for j, a in enumerate(axes)]
                  for i in range(lhs)]
    else:
        for a in axes:
            if a.n < 1:
                raise StudyError(f"--set {a.target}=START:STOP:N needs N >= 1 points "
                                 "(or --lhs)")
        grids = [np.linspace(a.start, a.stop, a.n) for a in axes]
        points = list(itertools.product(*grids))
    return [Sample(i, {t: float(v) for t, v in zip(names, p, strict=True)})
            for i, p in enumerate(points)]


def sample_overrides(sample: Sample, fixed: dict | None = None) -> dict[str, dict]:
    """The ``{instance: {name: value}}`` of a sample on top of the fixed parameters."""
    from cosim.core.parameters import with_values

    def typed(target, value):
        s = _setting(target)
        return int(round(value)) if s is not None and s.kind == "Integer" else value

    return with_values(fixed, {t: typed(t, v) for t, v in sample.values.items()})

