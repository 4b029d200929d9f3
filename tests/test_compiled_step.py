"""The FMUs' compiled step (``BackhoeSlave.compiled_step``): the step the FMU binary takes
without entering Python must be :meth:`do_step`'s to the last bit, and decline everything else.

The slaves run here in-process on their own value array (as the binary sets it up), the
stepper beside :meth:`do_step`, called as the binary calls it: only when every input lies
inside its declared range (:func:`_binary_step`). ``tests/test_fmus.py`` compares whole FMI
sessions through the binary with and without the array (``_trace``), and the last tests here
check that a real host does take the compiled step and leaves every input out of range to
``do_step``.
"""

import gc
import math
import uuid

import pytest
from fmu_util import Fmu

from components.native import is_compiled as native_form
from fmus import DRIVE_TYPES
from fmus.backhoe_controller import Controller
from fmus.backhoe_hydraulic_power_unit import HydraulicPowerUnit
from fmus.backhoe_mechanics import BackhoeMechanics
from fmus.backhoe_payload import Payload
from fmus.backhoe_trajectory import Trajectory
from fmus.backhoe_valve_cylinder import BoomDrive, BucketDrive, DipperDrive, ExtenderDrive

DRIVES = {c.__name__: c for c in (BoomDrive, DipperDrive, ExtenderDrive, BucketDrive)}
#: the FMU types with a compiled step
STEPPED = {**DRIVES, "HydraulicPowerUnit": HydraulicPowerUnit,
           "BackhoeMechanics": BackhoeMechanics, "Trajectory": Trajectory,
           **{f"Controller_{law}": Controller for law in ("p", "vff-pi-hp", "3smc")},
           **{f"Payload_{kind}": Payload for kind in ("none", "chain", "pallet")}}
#: the parameter that an FMU type's variant sets
VARIANT = {Controller: "law", Payload: "kind"}
H = 1e-3


def _slave(cls, native, monkeypatch, variant=None):
    monkeypatch.setenv("BACKHOE_NATIVE", "1" if native else "0")
    s = cls(instance_name=f"{cls.__name__}_{native}", resources=None)
    _, _, _, kinds, lows, highs = s._fmi_buffer_layout()
    s._test_ranges = [(vr, lows[vr], highs[vr]) for vr, kind in enumerate(kinds) if kind == 1]
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    if variant is not None:
        setattr(s, VARIANT[cls], variant)
    s.exit_initialization_mode()
    assert getattr(s.model, "native", native_form(s.model.kernel)) is native
    return s


def _binary_step(s, step, t, h):
    """``fmi2DoStep``'s call of the stepper (``fmus/native/pyfmi2.c``): only with every input
    inside the range the slave gave the binary (NaN and infinities are out); 1 otherwise."""
    values = s._fmi_values
    if all(lo <= values[vr] <= hi for vr, lo, hi in s._test_ranges):
        return step(t, h)
    return 1


def _put(s, **values):
    for name, value in values.items():
        s._fmi_values[s._fmi_vr[name]] = value


def _served(s):
    """The values of the array the binary serves: all but those of the outputs computed
    when read (through Python; a compiled step leaves their slots as they were)."""
    return [v for v, kind in zip(s._fmi_values.tolist(), s._fmi_kinds, strict=True)
            if kind != 4]


def _inputs(s, k):
    """Inputs that vary, for a drive a command that reverses, saturates and now and then
    leaves its range (clamped), the piston moving; for the power unit load flows that step."""
    if isinstance(s, Trajectory):          # no inputs
        return {}
    if isinstance(s, BackhoeMechanics):    # the holding forces, a little more and less
        start = s._start_forces = getattr(s, "_start_forces", None) or tuple(
            getattr(s, n) for n in ("f_boom", "f_dipper", "f_extender", "f_bucket"))
        names = ("f_boom", "f_dipper", "f_extender", "f_bucket")
        values = {n: f * (1.0 + 0.05 * math.sin(0.01 * k + i)) for i, (n, f)
                  in enumerate(zip(names, start, strict=True))}
        return {**values, "f_tool_x": 100.0 * math.sin(0.03 * k), "f_tool_y": -500.0}
    if isinstance(s, Payload):             # the tool lifts the chain, then the pallet
        ty = -0.6 + 0.5 * math.sin(0.004 * k)
        return {"tool_x": 3.0, "tool_y": ty, "tool_vx": 0.1, "tool_vy": 2.0 * math.cos(0.004 * k)}
    if isinstance(s, Controller):          # the dipper tracks, the others drift a little
        x_ref = 0.3 + 0.1 * math.sin(0.005 * k)
        return {"x_ref": x_ref, "v_ref": 0.0005 * math.cos(0.005 * k),
                "x_dipper": x_ref + 0.002 * math.sin(0.07 * k) + (0.02 if k % 113 == 7 else 0),
                "x_boom": 0.4 + 1e-4 * math.sin(0.01 * k), "p_a": 60e5 + 20e5 * math.sin(0.03 * k),
                "p_b": 50e5 + (300.5e5 if k % 89 == 40 else 0.0)}  # now and then out: clamped
    if isinstance(s, HydraulicPowerUnit):
        q = 2e-4 * (1.0 + math.sin(0.02 * k)) + (4e-4 if k % 150 > 120 else 0.0)
        return {"q_boom": q, "q_dipper": 0.5 * q, "q_extender": 1e-5, "q_bucket": 0.25 * q}
    u = 80.0 * math.sin(0.02 * k) + (60.0 if k % 97 == 50 else 0.0)
    x = 0.5 * s._ranges["x"][1] + 0.01 * math.sin(0.01 * k)
    return {"u": u, "p_s": 190e5 + 5e5 * math.cos(0.03 * k), "x": x,
            "v": 0.01 * math.cos(0.01 * k)}


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("fmu_type", list(STEPPED))
def test_the_stepper_takes_the_steps_of_do_step_to_the_last_bit(fmu_type, native,
                                                                monkeypatch):
    variant = fmu_type.split("_")[1] if "_" in fmu_type else None
    a = _slave(STEPPED[fmu_type], native, monkeypatch, variant)
    b = _slave(STEPPED[fmu_type], native, monkeypatch, variant)
    pump = fmu_type == "HydraulicPowerUnit"
    step = a._fmi_stepper()
    assert step is not None and b._fmi_stepper() is not None
    read = a._fmi_reader()
    computed = [vr for vr, kind in enumerate(a._fmi_kinds) if kind == 4]
    assert (read is not None) is bool(computed)
    b._stepper = None          # b: every step through do_step
    taken = declined = 0
    t, saved = 0.0, None
    for k in range(600):
        h = H if k < 400 else 0.5e-3      # a new step size: declined once, then taken
        inputs = _inputs(a, k)
        _put(a, **inputs)
        _put(b, **inputs)
        if k in (300, 350):        # the binary pulls before any other Python call
            a._fmi_pull()
            b._fmi_pull()
        if k == 300:
            saved = (a._get_fmu_state(), b._get_fmu_state(), t)
        if k == 350:               # back to the state of k = 300 in both
            a._set_fmu_state(saved[0])
            b._set_fmu_state(saved[1])
            t = saved[2]
        if pump and k == 200:      # a new set point (tunable): do_step, then stepped again
            for s in (a, b):
                s._fmi_pull()
                s.set_real([s._fmi_vr["p_cmd"]], [180e5])
                s._fmi_values[s._fmi_vr["p_cmd"]] = 180e5
        if k % 50 == 25:           # outputs computed when read (the arm's holding forces)
            a._fmi_pull()
            b._fmi_pull()
            assert a.get_real(list(a._fmi_vr.values())) == b.get_real(list(b._fmi_vr.values()))
        if _binary_step(a, step, t, h) == 0:
            taken += 1
        else:
            declined += 1
            assert a.do_step(t, h)
        assert b.do_step(t, h)
        assert _served(a) == _served(b), k
        if read is not None and _binary_step(a, lambda *_: read(), t, h) == 0:
            # the binary's compiled read against the Python one (on_read)
            assert [a._fmi_values[vr] for vr in computed] == list(b.get_real(computed)), k
        t += h
    assert taken > 550 and declined >= 2   # the first step, clamps, the new size, set point
    a._fmi_pull()                  # the attributes follow the array
    assert a.time == b.time
    for name in a._outputs + a._inputs:    # those computed when read: when they are read
        if name not in a.computed_on_read:
            assert getattr(a, name) == getattr(b, name), name
    if computed:
        assert a.get_real(computed) == b.get_real(computed)
    assert a.model_state() == b.model_state()
    if pump:
        assert a.model.params.p_cmd == a._stepper.c.pcmd == 180e5


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("fmu_type", [t for t in STEPPED if t != "Trajectory"]
                         + ["pump_sum_overflows", "pump_new_set_point"])
def test_a_stepper_declines_anything_but_the_usual_step_and_changes_nothing(
        fmu_type, native, monkeypatch):
    """Another step size (every stepper); for the power unit load flows in range whose sum
    overflows, and a new set point. (Inputs out of range never reach a stepper: the host
    test below.)"""
    cls = {"pump_sum_overflows": HydraulicPowerUnit,
           "pump_new_set_point": HydraulicPowerUnit}.get(fmu_type) or STEPPED[fmu_type]
    s = _slave(cls, native, monkeypatch)
    step = s._fmi_stepper()
    assert s.do_step(0.0, H)               # the first step sets the step size
    assert step(H, H) == 0
    h = H
    if fmu_type == "pump_sum_overflows":
        _put(s, q_boom=1e308, q_bucket=1e308)
    elif fmu_type == "pump_new_set_point":
        _put(s, p_cmd=150e5)
    else:
        h = 2e-3
    before = repr((s._fmi_values.tolist(), s.model.get_state(), s._stepper.steps))
    assert step(2 * H, h) == 1
    assert repr((s._fmi_values.tolist(), s.model.get_state(), s._stepper.steps)) == before


#: through a host, inputs out of their range: (FMU type, the input, its value, whether
#: do_step takes the step: clamped inside the tolerance, refused outside or when not finite)
OUT_OF_RANGE = [
    ("DipperDrive", "u", math.nan, False), ("DipperDrive", "u", 100.5, True),
    ("DipperDrive", "p_s", -1.0, True), ("DipperDrive", "x", 10.0, False),
    ("DipperDrive", "v", math.inf, False), ("DipperDrive", "f_hold", math.nan, False),
    ("HydraulicPowerUnit", "q_dipper", math.nan, False),
    ("HydraulicPowerUnit", "q_boom", -math.inf, False),
    ("BackhoeMechanics", "f_tool_y", math.nan, False),
    ("BackhoeMechanics", "f_boom", 2e7, False),
    ("Controller", "p_b", 350.5e5, True), ("Controller", "x_dipper", math.nan, False)]


@pytest.mark.parametrize("fmu_type, name, value, taken", OUT_OF_RANGE,
                         ids=[f"{t}_{n}_{v}" for t, n, v, _ in OUT_OF_RANGE])
def test_a_host_steps_inputs_out_of_range_through_do_step(fmu_type, name, value, taken,
                                                          built, monkeypatch):
    """Through the binary in fmpy: a step with an input out of its range does not reach the
    compiled step (the binary checks every input first); ``do_step`` clamps it or refuses the
    step, naming it, exactly as with every call in Python; the next steps are compiled
    again."""
    path = built[DRIVE_TYPES["dipper"]] if fmu_type == "DipperDrive" else built[fmu_type]
    sessions = {}
    for python_values in (False, True):
        monkeypatch.setenv("BACKHOE_FMU_PYTHON_VALUES", "1" if python_values else "0")
        iname = f"{fmu_type}_{name}_{python_values}_{uuid.uuid4().hex}"   # unique: an earlier
        # test's slave of the same type may not be collected yet
        f = Fmu(path, iname)
        f.init()
        slave = next(o for o in gc.get_objects()
                     if type(o).__name__ == fmu_type and getattr(o, "instance_name", "") == iname)
        outputs = [v.name for v in f.md.modelVariables if v.causality == "output"]
        start = f.get(name)
        statuses, steps = [], []
        for k in range(6):
            f.set(**{name: value if k == 3 else start})
            try:
                f.step(k * H, H)
                statuses.append("ok")
            except Exception as exc:  # fmpy's FMICallException: the step refused
                statuses.append(type(exc).__name__)
            steps.append(None if slave._stepper is None else slave._stepper.steps)
        final = f.get(*outputs)
        f.close()                  # terminate: the clamps are reported
        sessions[python_values] = (statuses, final, [m.replace(iname, "") for _, m
                                                     in f.messages if name in m])
        if not python_values:
            assert steps[2:] == [2, 2, 3, 4], steps     # step 3 went to do_step
    assert sessions[False] == sessions[True]
    statuses, _, messages = sessions[False]
    assert (statuses[3] == "ok") is taken and messages


HOSTED = {"DipperDrive": {"u": lambda k: 20.0 * math.sin(0.1 * k)},
          "Payload": {"tool_y": lambda k: -0.5 + 0.4 * math.sin(0.05 * k),
                      "tool_vy": lambda k: 0.02 * math.cos(0.05 * k)},
          "BackhoeMechanics": {"f_tool_y": lambda k: -500.0 + 100.0 * math.sin(0.1 * k)},
          "Controller": {"x_ref": lambda k: 0.3 + 0.01 * math.sin(0.1 * k)}}


@pytest.mark.parametrize("fmu_type", list(HOSTED))
def test_the_compiled_step_and_read_are_what_a_host_steps_and_reads(fmu_type, built,
                                                                    monkeypatch):
    """Through the binary in fmpy: after the first step (do_step: it sets the step size) every
    step is the compiled one, and every read of an output computed when read (the payload's
    force, the arm's holding forces) is the compiled read, not ``on_read``; the values are
    those of a session with every call in Python."""
    path = built[DRIVE_TYPES["dipper"]] if fmu_type == "DipperDrive" else built[fmu_type]
    seen = {}
    for python_values in (False, True):
        monkeypatch.setenv("BACKHOE_FMU_PYTHON_VALUES", "1" if python_values else "0")
        name = f"{fmu_type}_{python_values}_{uuid.uuid4().hex}"   # unique, as above
        f = Fmu(path, name)
        slave = next(o for o in gc.get_objects()
                     if type(o).__name__ == fmu_type and getattr(o, "instance_name", "") == name)
        reads = []
        slave.on_read = lambda vrs, on_read=slave.on_read, reads=reads: (reads.append(vrs),
                                                                         on_read(vrs))
        f.init()
        outputs = [v.name for v in f.md.modelVariables if v.causality == "output"]
        got = []
        for k in range(50):
            f.set(**{n: fn(k) for n, fn in HOSTED[fmu_type].items()})
            f.step(k * H, H)
            got.append(f.get(*outputs))
        seen[python_values] = got
        stepper = slave._stepper
        if python_values:
            assert stepper is None and reads
        else:
            assert stepper is not None and stepper.steps == 49
            assert not reads       # every read was served by the binary
        f.close()
    assert seen[False] == seen[True]
