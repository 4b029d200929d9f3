"""Built FMUs through fmpy's low-level FMI 2 API (marked ``fmu``).

Each FMU validates, loads, initialises, steps 1000 times and terminates; several instances in
one process stay independent; each reproduces its component model step by step exactly; bad
input fails the step with a log message naming the variable; the SSP parses and is consistent.
"""

import math
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu
from fmu_util import Fmu
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from components.controllers import make_controller
from components.drive import ValveCylinder as Drive
from components.loads import PalletLoad
from components.mechanics import Arm, gravity_cylinder_forces
from components.parameters.control import VffPiHpParams
from components.parameters.hydraulics import drive_params
from components.power_unit import PowerUnit
from components.trajectory import Trajectory as Profile
from cosim.core.build import build_all
from cosim.core.system import connections, instances
from fmus import DRIVE_TYPES, FMU_TYPES
from fmus.packaging import PackagingError, PythonRuntime, package_fmu

pytestmark = pytest.mark.fmu
H = 1e-3


def fmu(built, fmu_type, name, **init):
    f = Fmu(built[fmu_type], name)
    f.init(**init)
    return f


# ---------------------------------------------------------------- modelDescription
@pytest.mark.parametrize("fmu_type", list(FMU_TYPES))
def test_model_description_is_complete_and_valid(built, fmu_type):
    path = built[fmu_type]
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    cs = md.coSimulation
    assert cs.canGetAndSetFMUstate and not cs.canSerializeFMUstate
    assert cs.canHandleVariableCommunicationStepSize
    assert float(md.defaultExperiment.stepSize) == pytest.approx(1e-3)
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, v.name
        if v.type == "Real":
            assert v.unit in units, (fmu_type, v.name)
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert len(md.outputs) == len(outputs) and md.initialUnknowns
    # dependencies are declared (not "all inputs"): mechanics states depend on no input
    if fmu_type == "BackhoeMechanics":
        deps = {u.variable.name: [d.name for d in u.dependencies] for u in md.outputs}
        assert deps["x_dipper"] == []
        assert sorted(deps["f_hold_boom"]) == ["f_tool_x", "f_tool_y"]


# ---------------------------------------------------------------- life cycle
INIT = {
    "HydraulicPowerUnit": {},
    "BoomDrive": {"x": 0.1, "f_hold": -5e4},
    "DipperDrive": {"x": 0.3, "f_hold": -2e4},
    "ExtenderDrive": {},
    "BucketDrive": {},
    "BackhoeMechanics": {"x0_boom": 0.1, "x0_extender": 0.02},
    "Payload": {"kind": "pallet", "tool_y": -0.8},
    "Trajectory": {"profile": "acceleration"},
    "Controller": {"law": "3smc", "x_boom": 0.1, "x_dipper": 0.5, "x_extender": 0.02,
                   "x_bucket": 0.3},
}


@pytest.mark.parametrize("fmu_type", list(FMU_TYPES))
def test_loads_initialises_steps_1000_times_and_terminates(built, fmu_type):
    f = fmu(built, fmu_type, f"{fmu_type}_1", **INIT[fmu_type])
    outs = [v.name for v in f.md.modelVariables if v.causality == "output"]
    for k in range(1000):
        f.step(k * H, H)
    values = f.get(*outs)
    values = values if isinstance(values, list) else [values]
    assert all(math.isfinite(v) for v in values)
    f.close()


def test_instances_are_independent_and_match_the_component(built):
    a = fmu(built, "BoomDrive", "boom", x=0.1, f_hold=-5e4)
    b = fmu(built, "DipperDrive", "dipper", x=0.3, f_hold=-2e4)
    ca, cb = Drive(drive_params("boom")), Drive(drive_params("dipper"))
    ca.initialize(p_s=200e5, x=0.1, force=-5e4)
    cb.initialize(p_s=200e5, x=0.3, force=-2e4)
    for k in range(600):
        ua, ub = 40 * math.sin(k * 0.01), -30 * math.cos(k * 0.013)
        va, vb = 0.01 * math.sin(k * 0.02), -0.02 * math.sin(k * 0.03)
        a.set(u=ua, v=va)
        b.set(u=ub, v=vb)
        a.step(k * H, H)
        b.step(k * H, H)
        ca.step(ua, 200e5, 0.1, va, H)
        cb.step(ub, 200e5, 0.3, vb, H)
        assert a.get("p_a", "p_b", "f", "q_s", "x_v") == [ca.p_a, ca.p_b, ca.force, ca.q_s,
                                                          ca.x_v]
        assert b.get("p_a", "p_b", "f", "q_s", "x_v") == [cb.p_a, cb.p_b, cb.force, cb.q_s,
                                                          cb.x_v]
    a.close()
    b.close()


def test_power_unit_matches_component(built):
    f = fmu(built, "HydraulicPowerUnit", "hpu")
    c = PowerUnit()
    c.initialize()
    for k in range(1500):
        q = 1.2e-3 if 200 <= k < 900 else 0.0
        f.set(q_dipper=q)
        f.step(k * H, H)
        c.step(q, H)
        assert f.get("p_s", "q_pump", "swash") == [c.p_s, c.q_pump, c.swash]
    f.close()


def test_mechanics_matches_component(built):
    x0 = (0.1, 0.5, 0.02, 0.3)
    f = fmu(built, "BackhoeMechanics", "arm", f_tool_x=0.0, f_tool_y=0.0,
            **{f"x0_{n}": x for n, x in zip(("boom", "dipper", "extender", "bucket"), x0,
                                            strict=True)})
    arm = Arm(x0=x0)
    g = gravity_cylinder_forces(x0)
    assert f.get("f_hold_boom", "f_hold_dipper") == pytest.approx(list(g[:2]), rel=1e-12)
    names = [f"{p}_{n}" for p in ("x", "v") for n in ("boom", "dipper", "extender", "bucket")]
    for k in range(800):
        forces = [g[i] + (2e3 * math.sin(0.01 * k) if i == 1 else 0.0) for i in range(4)]
        f.set(f_boom=forces[0], f_dipper=forces[1], f_extender=forces[2], f_bucket=forces[3],
              f_tool_y=-500.0)
        f.step(k * H, H)
        arm.step(forces, (0.0, -500.0), H)
        assert f.get(*names) == list(arm.get_state())
    f.close()


def test_payload_trajectory_controller_match_components(built):
    load = fmu(built, "Payload", "load", kind="pallet", tool_y=0.0)
    traj = fmu(built, "Trajectory", "traj", profile="progressive")
    ctrl = fmu(built, "Controller", "ctrl", law="vff-pi-hp", scenario="progressive",
               x_boom=0.1, x_dipper=0.5, x_extender=0.02, x_bucket=0.3)
    pallet = PalletLoad()
    prof = Profile("progressive")
    law = make_controller("vff-pi-hp", VffPiHpParams.for_scenario("progressive"),
                          x_hold=[0.1, 0.5, 0.02, 0.3])
    law.reset([0.1, 0.5, 0.02, 0.3])
    for k in range(2000):
        t = k * H
        ty, tvy = 0.9 + 0.3 * math.sin(t), 0.3 * math.cos(t)
        load.set(tool_y=ty, tool_vy=tvy)
        assert load.get("f_y") == pallet.force(0.0, ty, 0.0, tvy)[1]
        load.step(t, H)
        pallet.step(H, 0.0, ty, 0.0, tvy)
        xr, vr = traj.get("x_ref", "v_ref")
        # the FMU evaluates at t_prev + h, which may differ from k*h in the last bit
        assert (xr, vr) == pytest.approx(prof.evaluate(t)[:2], rel=1e-12, abs=1e-15)
        xd = xr + 1e-3 * math.sin(3 * t)
        ctrl.set(x_ref=xr, v_ref=vr, x_dipper=xd, p_a=50e5, p_b=90e5)
        ctrl.step(t, H)
        u = law.step(xr, vr, [0.1, xd, 0.02, 0.3], 50e5, 90e5, 200e5)
        assert ctrl.get("u_boom", "u_dipper", "u_extender", "u_bucket") == list(u)
        traj.step(t, H)
    for f in (load, traj, ctrl):
        f.close()


def test_state_rollback_through_fmi(built):
    f = fmu(built, "DipperDrive", "dipper", x=0.3, f_hold=-2e4)
    f.set(u=25.0)
    for k in range(50):
        f.step(k * H, H)
    state = f.fmu.getFMUstate()
    first = []
    for k in range(50, 80):
        f.step(k * H, H)
        first.append(f.get("p_a", "p_b"))
    f.fmu.setFMUstate(state)
    again = []
    for k in range(50, 80):
        f.step(k * H, H)
        again.append(f.get("p_a", "p_b"))
    assert first == again
    f.fmu.freeFMUstate(state)
    f.close()


def test_any_step_size(built):
    for h, n in ((1e-3, 200), (0.2e-3, 1000), (5e-3, 40)):
        f = fmu(built, "DipperDrive", "dipper", x=0.3, f_hold=-2e4)
        f.set(u=20.0)
        for k in range(n):
            f.step(k * h, h)
        assert math.isfinite(f.get("p_a"))
        f.close()


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("inputs, step, expect", [
    ({"u": float("nan")}, H, "input u = nan"),
    ({"p_s": float("inf")}, H, "input p_s = inf"),
    ({"x": 0.9}, H, "input x = 0.9 outside [0, 0.583]"),
    ({"x": -0.02}, H, "input x = -0.02 outside [0, 0.583] by more than 0.01"),
    ({"p_s": -5e5}, H, "input p_s = -500000.0 outside [0, 3.5e+07]"),
    ({"u": 250.0}, H, "input u = 250.0 outside [-100, 100]"),
    ({}, 0.0, "step size must be > 0"),
    ({}, -1e-3, "step size must be > 0"),
])
def test_bad_input_fails_the_step_with_a_named_message(built, inputs, step, expect):
    f = fmu(built, "DipperDrive", "dipper", x=0.3, f_hold=-2e4)
    f.step(0.0, H)
    before = f.get("p_a", "p_b", "f")
    f.set(**inputs)
    with pytest.raises(FMICallException):
        f.step(H, step)
    assert any(expect in m and "dipper" in m for _, m in f.messages), f.messages
    after = f.get("p_a", "p_b", "f")
    assert after == before and all(math.isfinite(v) for v in after)  # nothing NaN, nothing lost
    f.set(u=0.0, p_s=200e5, x=0.3)       # good inputs again: the instance steps on
    f.step(H, H)
    f.close()


@pytest.mark.parametrize("name, value, clamped", [
    ("x", -6.7e-7, 0.0),                # the arm's compliant end stop, a little past it
    ("x", 0.583 + 0.004, 0.583),
    ("u", 104.0, 100.0),                # a command past saturation
    ("p_s", -2e3, 0.0),
])
def test_inputs_slightly_out_of_range_are_clamped_with_a_warning(built, name, value, clamped):
    f = fmu(built, "DipperDrive", "dipper", x=0.3, f_hold=-2e4)
    f.set(**{name: value})
    f.step(0.0, H)                       # not a failed step
    warnings = [m for s, m in f.messages if s == 1 and f"input {name}" in m]
    assert len(warnings) == 1 and f"clamped to {clamped!r}" in warnings[0], f.messages
    f.set(**{name: value})               # the master transfers the same value again
    f.step(H, H)                         # counted, not logged again
    assert len([m for s, m in f.messages if s == 1 and f"input {name}" in m]) == 1
    f.fmu.terminate()
    assert any("clamped" in m and "in 2 step(s)" in m for _, m in f.messages), f.messages
    f.close(terminate=False)


def test_arm_rejects_non_finite_force(built):
    f = fmu(built, "BackhoeMechanics", "arm", x0_boom=0.1)
    f.set(f_dipper=float("nan"))
    with pytest.raises(FMICallException):
        f.step(0.0, H)
    assert any("f_dipper" in m for _, m in f.messages)
    f.close()


@pytest.mark.parametrize("fmu_type, params, expect", [
    ("DipperDrive", {"k_a_scale": -1.0}, "k_a_scale"),
    ("Controller", {"law": "pid"}, "law"),
    ("Payload", {"kind": "anvil"}, "kind"),
    ("Trajectory", {"profile": "zigzag"}, "profile"),
    ("HydraulicPowerUnit", {"v_control": -1.0}, "v_control"),
    ("BackhoeMechanics", {"x0_dipper": 2.0}, "dipper"),
])
def test_bad_parameters_fail_initialisation_naming_them(built, fmu_type, params, expect):
    f = Fmu(built[fmu_type], "bad")
    with pytest.raises(FMICallException) as info:
        f.init(**params)
    assert info.value.status == 3  # fmi2Error: this instance only, it can still be freed
    assert any(expect in m for _, m in f.messages), f.messages
    f.close(terminate=False)


# ---------------------------------------------------------------- build and SSP
def test_ssp_is_parsed_by_fmpy_and_consistent(built):
    ssd = read_ssd(str(built["ssp"]))
    elements = {e.name: e for e in ssd.system.elements}
    assert set(elements) == {i.name for i in instances()}
    assert len(ssd.system.connections) == len(connections())
    mds = {t: read_model_description(str(built[t])) for t in FMU_TYPES}
    types = {i.name: i.fmu_type for i in instances()}
    for c in ssd.system.connections:
        out = {v.name: v for v in mds[types[c.startElement]].modelVariables}[c.startConnector]
        inp = {v.name: v for v in mds[types[c.endElement]].modelVariables}[c.endConnector]
        assert out.causality == "output" and inp.causality == "input", c
        assert out.unit == inp.unit, c
    # every input of every instance is connected exactly once
    ends = [(c.endElement, c.endConnector) for c in ssd.system.connections]
    assert len(ends) == len(set(ends))
    for name, t in types.items():
        for v in mds[t].modelVariables:
            if v.causality == "input":
                assert (name, v.name) in ends, (name, v.name)


def test_rebuild_only_what_changed(built):
    out = built.ssp.parent
    mtimes = {t: built[t].stat().st_mtime_ns for t in [*FMU_TYPES, "ssp"]}
    build_all(out, quiet=True)
    assert {t: built[t].stat().st_mtime_ns for t in [*FMU_TYPES, "ssp"]} == mtimes


def test_missing_wrapper_is_a_clear_packaging_error(tmp_path):
    with pytest.raises(PackagingError, match="Nope: wrapper module .*does_not_exist.py"):
        package_fmu("Nope", tmp_path / "does_not_exist.py", "Nope", tmp_path / "Nope.fmu",
                    tmp_path / "binary.so")


def test_a_wrapper_importing_scipy_is_refused(tmp_path):
    """What an FMU imports at run time is checked at build time: the standard library, numpy
    and its own bundle only (scipy in an FMU crashed C hosts at exit)."""
    from cosim.core.build import wrapper_path

    bad = tmp_path / "backhoe_trajectory.py"
    bad.write_text(wrapper_path("Trajectory").read_text() + "\nimport scipy.linalg  # noqa\n")
    from fmus.packaging import compile_binary

    binary = compile_binary(tmp_path / "b.so")
    with pytest.raises(PackagingError, match="imports .*scipy.* at run time"):
        package_fmu("Trajectory", bad, "Trajectory", tmp_path / "T.fmu", binary,
                    PythonRuntime.current())


def test_the_fmu_states_what_it_needs(built):
    z = zipfile.ZipFile(built["DipperDrive"])
    names = z.namelist()
    text = z.read("resources/requirements.txt").decode()
    assert text.split() == ["numpy>=1.23"]  # the lowest the code needs; no scipy at run time
    cfg = dict(line.split("=", 1) for line in z.read("resources/fmi2-python.cfg").decode()
               .splitlines() if "=" in line and not line.startswith("#"))
    assert cfg["package"].startswith("backhoe_fmu_") and cfg["class"] == "DipperDrive"
    assert f"resources/{cfg['package']}/components/drive.py" in names
    assert f"resources/{cfg['package']}/pythonfmu/fmi2slave.py" in names
    assert "binaries/linux64/DipperDrive.so" in names and "documentation/index.html" in names
    # a binary for each platform built (tests/test_platforms.py reads them), and no other
    binaries = {n for n in names if n.startswith("binaries/") and not n.endswith("/")}
    assert binaries == {"binaries/linux64/DipperDrive.so", "binaries/win64/DipperDrive.dll",
                        "binaries/darwin64/DipperDrive.dylib",
                        "binaries/aarch64-darwin/DipperDrive.dylib"}
    md = z.read("modelDescription.xml").decode()
    assert "PythonRuntime" in md and "numpy&gt;=1.23" in md and 'requiresPython="&gt;=3.10"' in md
    doc = z.read("documentation/index.html").decode()
    assert "BACKHOE_FMU_PYTHON" in doc and "libpython" in doc


# ---------------------------------------------------------------- state hygiene
def _inputs(built, fmu_type):
    md = read_model_description(str(built[fmu_type]))
    return [v.name for v in md.modelVariables if v.causality == "input"]


HYGIENE = [(t, name) for t in FMU_TYPES for name in
           {"HydraulicPowerUnit": ["q_boom", "q_dipper", "q_extender", "q_bucket"],
            **{d: ["u", "p_s", "x", "v", "f_hold"] for d in DRIVE_TYPES.values()},
            "BackhoeMechanics": ["f_boom", "f_dipper", "f_extender", "f_bucket", "f_tool_x",
                                 "f_tool_y"],
            "Payload": ["tool_x", "tool_y", "tool_vx", "tool_vy"],
            "Trajectory": [],
            "Controller": ["x_ref", "v_ref", "x_boom", "x_dipper", "x_extender", "x_bucket",
                           "p_a", "p_b", "p_s"]}[t]]


def test_the_hygiene_list_names_every_input(built):
    for t in FMU_TYPES:
        assert sorted(n for f, n in HYGIENE if f == t) == sorted(_inputs(built, t)), t


@pytest.mark.parametrize("fmu_type, name", HYGIENE, ids=[f"{t}-{n}" for t, n in HYGIENE])
@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(bad=st.sampled_from([float("nan"), float("inf"), -float("inf"), 1e300, -1e300]),
       when=st.integers(0, 20))
def test_a_rejected_input_leaves_the_fmu_able_to_step(built, fmu_type, name, bad, when):
    """Bad value -> the step is rejected (state and outputs kept, none non-finite) -> good value
    -> the FMU steps on, as if the bad value had never been set."""
    f = fmu(built, fmu_type, f"{fmu_type}_hygiene", **INIT[fmu_type])
    ref = fmu(built, fmu_type, f"{fmu_type}_reference", **INIT[fmu_type])
    outs = [v.name for v in f.md.modelVariables if v.causality == "output"]
    good = f.get(name)
    for k in range(when):
        f.step(k * H, H)
        ref.step(k * H, H)
    before = f.get(*outs)
    f.set(**{name: bad})
    during = f.get(*outs)              # feedthrough outputs read with the bad input set
    assert all(math.isfinite(v) for v in during)
    rejected = True
    try:
        f.step(when * H, H)
    except FMICallException as exc:
        assert exc.status == 2          # fmi2Discard: not this instance's end
    else:
        rejected = False                # 1e300 may be a legal (huge) force for some inputs
    if rejected:
        assert f.get(*outs) == before and any(name in m for _, m in f.messages)
        f.set(**{name: good})
        f.step(when * H, H)            # the same step again, now with the good value
        ref.step(when * H, H)
        for k in range(when + 1, when + 5):
            f.step(k * H, H)
            ref.step(k * H, H)
        assert f.get(*outs) == ref.get(*outs)
    assert all(math.isfinite(v) for v in f.get(*outs)) or not rejected
    f.close()
    ref.close()


@pytest.mark.parametrize("fmu_type", list(FMU_TYPES))
def test_every_fmu_accepts_long_steps(built, fmu_type):
    """doStep accepts any H > 0 (internal sub-steps; cost proportional to H): 10 s at once."""
    f = fmu(built, fmu_type, f"{fmu_type}_long", **INIT[fmu_type])
    f.step(0.0, 10.0)
    outs = [v.name for v in f.md.modelVariables if v.causality == "output"]
    values = f.get(*outs)
    assert all(math.isfinite(v) for v in (values if isinstance(values, list) else [values]))
    f.close()


# ---------------------------------------------------------------- the default system built in
def _variables(built, fmu_type):
    return {v.name: v for v in read_model_description(str(built[fmu_type])).modelVariables}


def test_each_drive_is_an_fmu_of_its_own(built):
    """No host can run one drive's valve and cylinder in another's place: the drive is the FMU
    type, not a parameter."""
    for cylinder, fmu_type in DRIVE_TYPES.items():
        md = read_model_description(str(built[fmu_type]))
        v = {x.name: x for x in md.modelVariables}
        p = drive_params(cylinder)
        assert "drive" not in v
        assert float(v["x"].max) == p.cylinder.stroke and float(v["p_a"].max) == p.p_ceiling
        assert md.description.startswith(f"{cylinder.capitalize()} drive")
        assert p.valve.name in md.description


def test_the_start_values_are_the_default_system(built, tmp_path):
    """A host that applies no parameter and propagates no initial value runs the default
    system from its equilibrium: every parameter of the default run is its FMU's start value,
    and every input starts at the value our master's initialisation propagates to it."""
    from cosim.core.master import Execution
    from cosim.core.ssp import check_system, read_system
    from cosim.core.system import DEFAULT_RUN, run_parameters
    from cosim.core.system import FMU_TYPES as TYPES

    for inst, values in run_parameters(*DEFAULT_RUN).items():
        v = _variables(built, TYPES[inst])
        for name, value in values.items():
            start = v[name].start
            assert (start == value if isinstance(value, str) else float(start) == value), \
                (inst, name, start, value)
    system = read_system(built["ssp"], tmp_path / "ssp")
    ex = Execution(system, check_system(system), coupling="jacobi", workdir=tmp_path / "fmus")
    ex.setup()
    try:
        ex.initialize()
        for c in connections():
            start = float(_variables(built, TYPES[c.end_element])[c.end_connector].start)
            propagated = ex.output(c.start_element, c.start_connector)
            assert start == pytest.approx(propagated, rel=1e-12, abs=1e-12), str(c)
    finally:
        ex.terminate()


@pytest.mark.parametrize("coupling", ["jacobi", "gauss-seidel"])
def test_a_host_that_applies_no_parameters_runs_the_default_system(built, tmp_path, coupling):
    """The system with every parameter binding dropped (as the FMU container and Ecos without
    --parameterSet do) runs exactly the default run, with no warning and a clean terminate."""
    from dataclasses import replace

    from cosim.core.master import Execution
    from cosim.core.ssp import check_system, read_system
    from cosim.core.system import DEFAULT_RUN, run_parameters

    system = read_system(built["ssp"], tmp_path / "ssp")
    bare = replace(system, components={n: replace(c, parameters={}, parameter_sets={})
                                       for n, c in system.components.items()})
    runs = {}
    for label, sys_, params in (("bare", bare, None),
                                ("default", system, run_parameters(*DEFAULT_RUN))):
        ex = Execution(sys_, check_system(sys_), coupling=coupling, parameters=params,
                       outputs={"arm": ["x_dipper"]}, workdir=tmp_path / label)
        ex.setup()
        x = []
        try:
            ex.initialize()
            for _ in range(1500):
                ex.do_step()
                x.append(ex.output("arm", "x_dipper"))
        finally:
            ex.terminate()
        statuses = {(n, s) for n in ex.slaves for s, _ in ex.log(n)}
        assert not [m for n in ex.slaves for s, m in ex.log(n) if s != "ok"], statuses
        assert all(s.fmu.worst_status == 0 for s in ex.slaves.values())
        runs[label] = x
    assert runs["bare"] == runs["default"]


def test_terminate_returns_ok_after_clamped_inputs_and_reports_them(built):
    """Each clamp returned its warning when it happened; fmi2Terminate returns fmi2OK (the FMU
    container counts anything else as a failure to terminate) and logs the summary."""
    f = fmu(built, "ExtenderDrive", "extender")
    f.set(x=-1e-6)                       # a little past the end stop: clamped, a warning
    f.step(0.0, H)
    f.set(x=-2e-6)
    f.step(H, H)
    assert f.fmu.terminate() == 0
    summary = [m for s, m in f.messages if "in 2 step(s)" in m]
    assert len(summary) == 1 and "input x was clamped" in summary[0], f.messages
    f.close(terminate=False)


def test_the_call_floor_has_each_fmu_type_with_its_variables_and_an_idle_step(built, tmp_path):
    """``python -m cosim bench``'s floor: each FMU is its own type (the four drives share a
    wrapper module), with the model's variables, and its doStep leaves the outputs alone."""
    from cosim.core.build import build_floor

    floor = build_floor(tmp_path)
    for fmu_type in FMU_TYPES:
        md = read_model_description(floor[fmu_type])
        model = read_model_description(built[fmu_type])
        assert md.modelName == fmu_type
        assert [v.name for v in md.modelVariables] == [v.name for v in model.modelVariables]
    spool = {}
    for name, path in (("floor", floor["DipperDrive"]), ("model", built["DipperDrive"])):
        f = Fmu(path, f"dipper_{name}")
        f.init(**INIT["DipperDrive"])
        before = f.get("x_v")
        f.set(u=100.0)
        for k in range(50):
            f.step(k * H, H)
        spool[name] = (before, f.get("x_v"))
        f.close()
    assert spool["floor"][1] == spool["floor"][0]
    assert spool["model"][1] != spool["model"][0]   # the model's spool opens in 50 ms


# ---------------------------------------------------------------- values in the binary
def _trace(path, fmu_type, seed, python_values, monkeypatch, init=None):
    """A random Step Mode session of one FMU - inputs set inside, at the edge of and outside
    their ranges and NaN, outputs read before steps (direct feedthrough), a state saved and
    restored - as (call, status, values) records and the log."""
    import random

    from fmpy.fmi1 import FMICallException

    monkeypatch.setenv("BACKHOE_FMU_PYTHON_VALUES", "1" if python_values else "0")
    f = Fmu(path, fmu_type)
    f.init(**(INIT[fmu_type] if init is None else init))
    reals = [v for v in f.md.modelVariables if v.type == "Real"]
    inputs = [v for v in reals if v.causality == "input"]
    readable = [v.valueReference for v in reals]
    rng = random.Random(seed)
    records = []

    def call(name, fn, *args):
        try:
            result = fn(*args)
            records.append((name, "ok", repr(result)))
        except FMICallException as exc:
            records.append((name, "status", exc.status))

    state = None
    for k in range(60):
        for v in rng.sample(inputs, rng.randint(0, len(inputs))):
            start = float(v.start or 0.0)
            lo = float(v.min) if v.min is not None else start - 1.0
            hi = float(v.max) if v.max is not None else start + 1.0
            r = rng.random()
            value = (math.nan if r < 0.03 else hi + 1e-9 * (1 + abs(hi)) if r < 0.08
                     else lo - 10.0 * (1 + abs(lo)) if r < 0.1
                     else start + (rng.random() - 0.5) * 0.02 * (hi - lo))
            call("set", f.fmu.setReal, [v.valueReference], [value])
        if rng.random() < 0.3:
            call("get before step", f.fmu.getReal, readable)
        if k == 20:
            state = f.fmu.getFMUstate()
        if k == 40 and state is not None:
            call("set state", f.fmu.setFMUstate, state)
        call("step", f.fmu.doStep, k * H, H)
        call("get", f.fmu.getReal, readable)
    if state is not None:
        f.fmu.freeFMUstate(state)
    f.close()
    return records, f.messages


@pytest.mark.parametrize("fmu_type, init", [(t, None) for t in FMU_TYPES]
                         + [("Payload", {"kind": "chain", "tool_y": -0.8})])
def test_values_kept_in_the_binary_change_no_value_status_or_message(built, fmu_type, init,
                                                                    monkeypatch):
    """The binary's Step Mode fast path (set/get without Python) against every call in
    Python: the same values to the last bit, the same statuses and the same log."""
    for seed in (1, 2):
        fast = _trace(built[fmu_type], fmu_type, seed, False, monkeypatch, init)
        slow = _trace(built[fmu_type], fmu_type, seed, True, monkeypatch, init)
        assert fast[0] == slow[0]
        assert fast[1] == slow[1]
        assert any(r[0] == "step" and r[1] == "ok" for r in fast[0])


def test_the_stock_pythonfmu_floor_builds_and_runs_in_our_master(built, tmp_path):
    """``python -m cosim bench``'s stock floor: nine FMUs of pythonfmu's own builder and
    binary, with the model's variables and no units or dependencies declared - a system file
    of FMUs that declare neither (an SSD without Units; outputs that depend on every input, as
    FMI 2.0 reads a missing ``dependencies``) - run by our master."""
    from cosim.core.build import build_stock_floor
    from cosim.core.engine import run_cosim

    stock = build_stock_floor(built, tmp_path / "stock")
    for fmu_type in FMU_TYPES:
        md = read_model_description(stock[fmu_type])
        assert md.modelName == fmu_type
        with zipfile.ZipFile(stock[fmu_type]) as z:
            assert not any("backhoe_fmu_" in n for n in z.namelist())   # pythonfmu's own
        assert [v.name for v in md.modelVariables] == [
            v.name for v in read_model_description(built[fmu_type]).modelVariables]
    r = run_cosim("progressive", "vff-pi-hp", duration=0.2, ssp=stock.ssp)
    assert r.error is None and r.n == 201
    assert max(r.x_dipper) == min(r.x_dipper)      # nothing moves: no model work
