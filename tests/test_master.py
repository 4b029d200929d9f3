"""The master on small FMUs of known behaviour (``tests/c_fmu/linear_element.c``).

Each element is ``x' = a x + b u, y = c x + d u + offset`` advanced by the exact zero-order
hold, so chains and loops of them have closed-form sampled-data solutions: integer arithmetic
in time, the Gauss-Seidel and Jacobi couplings and a custom order are checked against them to
the last bit. Also: an algebraic loop solved at initialisation (and one that cannot be), a
failing FMU, observers and manipulators.
"""

import math
from pathlib import Path

import pytest
from c_fmu.build_c_fmu import build_linear

from cosim.core import native_loop
from cosim.core.master import CosimError, Execution, Sampler, coupling_order
from cosim.core.ssp import ComponentSpec, ConnectionSpec, SystemSpec, check_system

H = 0.01


@pytest.fixture(scope="module")
def element(tmp_path_factory):
    """Build LinearElement variants on demand: element(**start_values) -> .fmu path."""
    out = tmp_path_factory.mktemp("linear")
    cache: dict[tuple, Path] = {}

    def make(**starts):
        key = tuple(sorted(starts.items()))
        if key not in cache:
            cache[key] = build_linear(out, f"E{len(cache)}", **starts)
        return cache[key]

    return make


def system(components: dict[str, tuple[Path, dict]], connections: list[tuple[str, str]],
           order=()):
    comps = {n: ComponentSpec(n, p, params) for n, (p, params) in components.items()}
    spec = SystemSpec("test", comps, [ConnectionSpec.of(a, b) for a, b in connections], None,
                      Path("."), tuple(order))
    return spec, check_system(spec)


@pytest.fixture(params=["native", "python"])
def loop(request, monkeypatch):
    """Each test of a run through the master's compiled loop and through its Python loop."""
    if request.param == "native":
        monkeypatch.setenv(native_loop.ENV, "1")   # the compiled loop, or an error
        assert native_loop.library() is not None
    else:
        monkeypatch.setenv(native_loop.ENV, "0")
    return request.param


def run(spec, fmus, n, **kw):
    ex = Execution(spec, fmus, step_size=H, outputs={c: ["y", "x"] for c in spec.components},
                   **kw)
    ex.setup()
    try:
        ex.initialize()
        assert ex.advance(n) == n
        return ex, {name: {v: ex.output(name, v) for v in s.out_index}
                    for name, s in ex.slaves.items()}
    finally:
        ex.terminate()


# ---------------------------------------------------------------- a chain
def chain(element, order=()):
    src = element(c=0.0, offset=1.0)            # y = 1
    integ = element(b=1.0)                      # x' = u, y = x
    return system({"src": (src, {}), "i1": (integ, {}), "i2": (integ, {})},
                  [("src.y", "i1.u"), ("i1.y", "i2.u")], order)


@pytest.mark.parametrize("coupling, order, lag", [
    ("gauss-seidel", ("src", "i1", "i2"), 0),   # i2 sees i1 at t + h
    ("jacobi", ("src", "i1", "i2"), 1),         # every instance sees the outputs at t
    ("gauss-seidel", ("i2", "i1", "src"), 1),   # i2 before i1: it sees i1 at t
])
def test_a_chain_of_integrators_has_its_exact_sampled_solution(element, coupling, order, lag,
                                                                loop):
    spec, fmus = chain(element, order)
    n = 250
    ex, out = run(spec, fmus, n, coupling=coupling, order=order)
    assert ex.time == ex.t0 + n * H and ex.n == n           # integer time
    # i1 integrates the constant 1; i2 integrates i1's output one step later or at once
    x1 = x2 = 0.0
    for _ in range(n):
        x1_before = x1
        x1 += 1.0 * H
        x2 += (x1 if lag == 0 else x1_before) * H
    assert out["i1"]["y"] == x1 and out["i2"]["y"] == x2
    assert x2 == pytest.approx(H * H * (n * (n + 1) / 2 if lag == 0 else (n - 1) * n / 2),
                               rel=1e-12)


def test_the_order_comes_from_the_system_or_the_connections(element):
    spec, fmus = chain(element)
    assert coupling_order(spec, fmus) == ["src", "i1", "i2"]      # derived: sources first
    spec, fmus = chain(element, order=("i2", "src", "i1"))
    assert coupling_order(spec, fmus) == ["i2", "src", "i1"]      # the system's annotation
    with pytest.raises(ValueError, match="unknown \\['x'\\], missing \\['i2'\\]"):
        Execution(spec, fmus, order=["src", "i1", "x"])
    with pytest.raises(ValueError, match="coupling must be one of"):
        Execution(spec, fmus, coupling="newton")


# ---------------------------------------------------------------- a feedback loop
@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_a_feedback_loop_has_its_exact_sampled_solution(element, coupling, loop):
    """Plant x' = u, controller y = -k x (direct feedthrough), x0 = 1."""
    k = 8.0
    spec, fmus = system({"ctrl": (element(c=0.0, d=-k), {}),
                         "plant": (element(b=1.0, x0=1.0), {})},
                        [("plant.y", "ctrl.u"), ("ctrl.y", "plant.u")], ("ctrl", "plant"))
    n = 300
    _, out = run(spec, fmus, n, coupling=coupling)
    x, x_prev = 1.0, 1.0
    for _ in range(n):
        # Gauss-Seidel: the controller sees x at t; Jacobi: its output was computed from the
        # plant's output one step earlier
        u = -k * (x if coupling == "gauss-seidel" else x_prev)
        x_prev, x = x, x + 1.0 * u * H
    assert out["plant"]["x"] == x
    if coupling == "gauss-seidel":
        assert x == pytest.approx((1.0 - k * H) ** n, rel=1e-10)


# ---------------------------------------------------------------- initialisation
def test_an_algebraic_loop_at_initialisation_is_solved(element):
    """y1 = u1 / 2 + 1, y2 = u2 / 2, y1 -> u2, y2 -> u1: y1 = 4/3, y2 = 2/3."""
    spec, fmus = system({"e1": (element(c=0.0, d=0.5, offset=1.0), {}),
                         "e2": (element(c=0.0, d=0.5), {})},
                        [("e1.y", "e2.u"), ("e2.y", "e1.u")])
    ex, out = run(spec, fmus, 0)
    assert out["e1"]["y"] == pytest.approx(4.0 / 3.0, abs=1e-15)
    assert out["e2"]["y"] == pytest.approx(2.0 / 3.0, abs=1e-15)
    assert 2 < ex.init_passes < 60


def test_an_algebraic_loop_that_diverges_is_named(element):
    spec, fmus = system({"e1": (element(c=0.0, d=2.0, offset=1.0), {}),
                         "e2": (element(c=0.0, d=2.0), {})},
                        [("e1.y", "e2.u"), ("e2.y", "e1.u")])
    with pytest.raises(CosimError, match="did not settle in 40 passes"):
        run(spec, fmus, 0, max_init_passes=40)


def test_parameters_of_the_system_and_of_the_run(element):
    spec, fmus = system({"e": (element(), {"x0": 2.0, "c": 3.0})}, [])
    _, out = run(spec, fmus, 1, parameters={"e": {"offset": 0.5}})
    assert out["e"]["y"] == 3.0 * 2.0 + 0.5
    with pytest.raises(ValueError, match="unknown instance 'f'"):
        Execution(spec, fmus, parameters={"f": {}})


# ---------------------------------------------------------------- failures
def test_a_failing_fmu_stops_the_run_naming_instance_time_and_its_log(element, loop):
    spec, fmus = chain(element)
    spec.components["i2"] = ComponentSpec("i2", element(b=1.0, fail_time=0.5), {})
    fmus = check_system(spec)
    ex = Execution(spec, fmus, step_size=H)
    rows = []
    ex.add_sampler(Sampler(lambda k, r, _t: rows.extend(r.tolist()), start=[("time",)],
                           end=[("out", "i1", "y")]))
    ex.setup()
    ex.initialize()
    with pytest.raises(CosimError) as info:
        ex.advance(100)                     # the failure is in the middle of the call
    err = info.value
    assert err.instance == "i2" and err.time == pytest.approx(0.5)
    assert "fmi2DoStep returned fmi2Error" in str(err) and "failing on purpose" in str(err)
    assert ex.n == 50                       # the steps before it are kept
    assert len(rows) == 50 and rows[-1] == [ex.t0 + 49 * H, pytest.approx(0.5)]
    assert ex.slaves["i2"].fmu.worst_status == 3
    ex.terminate()                          # FMI: after fmi2Error only freeing it


# ---------------------------------------------------------------- observers and manipulators
def test_observers_see_every_step_and_manipulators_act_before_it(element):
    spec, fmus = chain(element)
    seen: list[tuple[float, float]] = []

    def drive_harder(ex, t):
        if math.isclose(t, 1.0):
            ex.override_input("i1", "u", 3.0)     # instead of the source's 1
        if math.isclose(t, 1.5):
            ex.override_input("i1", "u", None)    # back to the connection

    def observe(ex):
        seen.append((ex.time, ex.output("i1", "y")))

    ex = Execution(spec, fmus, step_size=H)
    ex.manipulators.append(drive_harder)
    ex.observers.append(observe)
    ex.setup()
    ex.initialize()
    with pytest.raises(ValueError, match="connected input; use override_input"):
        ex.set_real("i1", "u", 2.0)
    for _ in range(200):
        ex.do_step()
    ex.terminate()
    assert [t for t, _ in seen] == [ex.t0 + k * H for k in range(1, 201)]
    slope = [(b - a) / H for (_, a), (_, b) in zip(seen, seen[1:], strict=False)]
    assert slope[98] == pytest.approx(1.0) and slope[100] == pytest.approx(3.0)
    assert slope[150] == pytest.approx(1.0)
    assert seen[-1][1] == pytest.approx(2.0 + 0.5 * 2.0)   # 2 s at 1, plus 0.5 s at +2


# ---------------------------------------------------------------- multi-rate
def test_fast_instances_exchange_at_their_own_step(element, loop):
    """i1 and i2 step at H/4 and exchange every H/4 (Gauss-Seidel): the chain's solution at the
    fast step, while the source (at H) is sampled as before."""
    spec, fmus = chain(element)
    n, m = 60, 4
    ex, out = run(spec, fmus, n, steps={"i1": H / m, "i2": H / m})
    assert ex.ticks == m and ex.time == ex.t0 + n * H
    h = H / m
    x1 = x2 = 0.0
    for _ in range(n * m):
        x1 += 1.0 * h
        x2 += x1 * h
    assert out["i1"]["y"] == pytest.approx(x1, rel=1e-13)
    assert out["i2"]["y"] == pytest.approx(x2, rel=1e-13)
    assert x2 == pytest.approx(h * h * (n * m) * (n * m + 1) / 2, rel=1e-12)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_a_slow_controller_samples_a_fast_plant_once_per_step(element, coupling, loop):
    """The controller (y = -k x, at H) and the plant x' = a x + u (at H/8): the controller
    samples x once per H and its command is held. Gauss-Seidel: the single-rate sampled-data
    solution, whatever the plant's step. Jacobi: the plant's first tick uses the previous
    command, its other seven the new one (it sees every output as it was at the start of its
    tick, as in libcosim). The plant steps at t0 + j H/8."""
    k, a = 8.0, -3.0
    ctrl, plant = element(c=0.0, d=-k), element(a=a, b=1.0, x0=1.0)
    spec, fmus = system({"ctrl": (ctrl, {}), "plant": (plant, {})},
                        [("plant.y", "ctrl.u"), ("ctrl.y", "plant.u")], ("ctrl", "plant"))
    times = []
    n = 120
    ex, out = run(spec, fmus, n, coupling=coupling, steps={"plant": H / 8})
    def zoh(x, u, h):
        return math.exp(a * h) * x + (math.exp(a * h) - 1.0) / a * u

    x, u_held = 1.0, -k * 1.0      # Jacobi: the command computed in Initialization Mode
    for _ in range(n):
        if coupling == "gauss-seidel":
            x = zoh(x, -k * x, H)
        else:
            u_new = -k * x
            x = zoh(x, u_held, H / 8)
            for _ in range(7):
                x = zoh(x, u_new, H / 8)
            u_held = u_new
    assert out["plant"]["x"] == pytest.approx(x, rel=1e-11, abs=1e-15)
    ex2 = Execution(spec, fmus, step_size=H, steps={"plant": H / 8})
    ex2.tick_observers.append(lambda e, t, dt: times.append((t, dt)))
    ex2.setup()
    ex2.initialize()
    ex2.do_step()
    ex2.do_step()
    ex2.terminate()
    assert [t for t, _ in times] == pytest.approx([j * H / 8 for j in range(16)], abs=1e-15)
    assert {dt for _, dt in times} == {H / 8}


def test_steps_that_do_not_divide_the_communication_step_are_named(element):
    spec, fmus = chain(element)
    with pytest.raises(ValueError, match="the step of i1 must be the communication step 0.01 s "
                                         "divided by a whole number, got 0.003 s"):
        Execution(spec, fmus, step_size=H, steps={"i1": 0.003})
    with pytest.raises(ValueError, match="divided by a whole number, got 0.02 s"):
        Execution(spec, fmus, step_size=H, steps={"i1": 0.02})
    with pytest.raises(ValueError, match="unknown instances \\['nope'\\]"):
        Execution(spec, fmus, step_size=H, steps={"nope": H})
    ex = Execution(spec, fmus, step_size=H, steps={"i1": H / 2, "i2": H / 3})
    assert ex.ticks == 6 and ex.step_of("src") == H and ex.step_of("i2") == H / 3


# ---------------------------------------------------------------- samplers, both loops
def sampled(spec, fmus, n, chunks, native, **kw):
    """Every row the samplers of a run see, over ``chunks`` calls of ``advance``."""
    ex = Execution(spec, fmus, step_size=H, outputs={"i2": ["y"]}, **kw)
    ex.native = native
    got = {"steps": [], "ticks": [], "k": []}

    def sink(k, rows, ticks):
        got["k"].append(k)
        got["steps"].extend(rows.tolist())
        got["ticks"].extend(ticks.tolist())

    ex.add_sampler(Sampler(sink, start=[("time",), ("out", "i1", "y")],
                           end=[("out", "i2", "y"), ("in", "i2", "u")],
                           tick=[("tick_time",), ("out", "i1", "y"), ("in", "i1", "u")]))
    ex.setup()
    ex.initialize()
    for c in chunks:
        if c == "override":
            ex.override_input("i1", "u", 2.5)   # between calls: the compiled plan follows
            continue
        assert ex.advance(c) == c
    ex.terminate()
    assert ex.n == n
    return got, ex


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
@pytest.mark.parametrize("steps", [{}, {"i1": H / 4, "i2": H / 2}])
def test_both_loops_give_the_same_rows(element, coupling, steps):
    """The compiled loop against the Python one, row for row, to the last bit; chunks of any
    length, an override between them, multi-rate ticks."""
    assert native_loop.library() is not None, native_loop.status()
    spec, fmus = chain(element)
    chunks = [1, 37, "override", 100, 2]
    a, ex_a = sampled(spec, fmus, 140, chunks, native=True, coupling=coupling, steps=steps)
    b, ex_b = sampled(spec, fmus, 140, chunks, native=False, coupling=coupling, steps=steps)
    assert a["steps"] == b["steps"] and a["ticks"] == b["ticks"]
    assert a["k"] == b["k"] == [0, 1, 38, 138]      # one delivery per call of advance
    blocks = []                             # ... of at most BLOCK steps
    ex = Execution(spec, fmus, step_size=H, coupling=coupling, steps=steps)
    ex.BLOCK = 7
    ex.add_sampler(Sampler(lambda k, rows, ticks: blocks.append((k, len(rows))),
                           start=[("time",)]))
    ex.setup()
    ex.initialize()
    assert ex.advance(20) == 20
    ex.terminate()
    assert blocks == [(0, 7), (7, 7), (14, 6)]
    ticks = ex_a.ticks
    assert len(a["steps"]) == 140 and len(a["ticks"]) == 140 and len(a["ticks"][0]) == ticks
    assert [r[0] for r in a["steps"]] == [ex_a.t0 + k * H for k in range(140)]
    assert [t[0] for r in a["ticks"] for t in r] == [
        ex_a.t0 + j * (H / ticks) for j in range(140 * ticks)]
    # the override: i1's input is 2.5 from step 38 on
    assert {t[2] for r in a["ticks"][38:] for t in r} == {2.5}
    assert ex_a.fmu_call_time() > 0.0


def test_a_bad_cell_is_named(element):
    spec, fmus = chain(element)
    ex = Execution(spec, fmus, step_size=H)
    ex.add_sampler(Sampler(lambda *a: None, start=[("out", "i1", "nope")]))
    ex.setup()
    ex.initialize()
    with pytest.raises(ValueError, match="no cell \\('out', 'i1', 'nope'\\) to sample"):
        ex.advance(3)
    ex.terminate()
