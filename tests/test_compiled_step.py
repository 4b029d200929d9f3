"""The FMUs' compiled step (``BackhoeSlave.compiled_step``): the step the FMU binary takes
without entering Python must be :meth:`do_step`'s to the last bit, and decline everything else.

The slaves run here in-process on their own value array (as the binary sets it up), the
stepper beside :meth:`do_step`; ``tests/test_fmus.py`` compares whole FMI sessions through the
binary with and without the array (``_trace``), and the last test here checks that a real host
does take the compiled step.
"""

import gc
import math

import pytest
from fmu_util import Fmu

from components.native import is_compiled as native_form
from fmus import DRIVE_TYPES
from fmus.backhoe_hydraulic_power_unit import HydraulicPowerUnit
from fmus.backhoe_mechanics import BackhoeMechanics
from fmus.backhoe_trajectory import Trajectory
from fmus.backhoe_valve_cylinder import BoomDrive, BucketDrive, DipperDrive, ExtenderDrive

DRIVES = {c.__name__: c for c in (BoomDrive, DipperDrive, ExtenderDrive, BucketDrive)}
#: the FMU types with a compiled step
STEPPED = {**DRIVES, "HydraulicPowerUnit": HydraulicPowerUnit,
           "BackhoeMechanics": BackhoeMechanics, "Trajectory": Trajectory}
H = 1e-3


def _slave(cls, native, monkeypatch):
    monkeypatch.setenv("BACKHOE_NATIVE", "1" if native else "0")
    s = cls(instance_name=f"{cls.__name__}_{native}", resources=None)
    s._fmi_buffer_layout()
    s.setup_experiment(0.0, None, None)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert getattr(s.model, "native", native_form(s.model.kernel)) is native
    return s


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
    a = _slave(STEPPED[fmu_type], native, monkeypatch)
    b = _slave(STEPPED[fmu_type], native, monkeypatch)
    pump = fmu_type == "HydraulicPowerUnit"
    step = a._fmi_stepper()
    assert step is not None and b._fmi_stepper() is not None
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
        if step(t, h) == 0:
            taken += 1
        else:
            declined += 1
            assert a.do_step(t, h)
        assert b.do_step(t, h)
        assert _served(a) == _served(b), k
        t += h
    assert taken > 550 and declined >= 2   # the first step, clamps, the new size, set point
    a._fmi_pull()                  # the attributes follow the array
    assert a.time == b.time
    for name in a._outputs + a._inputs:
        assert getattr(a, name) == getattr(b, name), name
    assert a.model_state() == b.model_state()
    if pump:
        assert a.model.params.p_cmd == a._stepper.c.pcmd == 180e5


@pytest.mark.parametrize("native", [True, False], ids=["compiled", "python"])
@pytest.mark.parametrize("bad", [{"u": math.nan}, {"u": 100.5}, {"p_s": -1.0},
                                 {"x": 10.0}, {"v": math.inf}, {"f_hold": math.nan},
                                 {"h": 2e-3}], ids=lambda b: f"{next(iter(b))}_bad")
def test_the_drive_stepper_declines_anything_but_the_usual_step_and_changes_nothing(
        native, bad, monkeypatch):
    s = _slave(DipperDrive, native, monkeypatch)
    step = s._fmi_stepper()
    assert s.do_step(0.0, H)               # the first step sets the step size
    assert step(H, H) == 0
    bad = dict(bad)
    h = bad.pop("h", H)
    _put(s, **bad)
    before = repr((s._fmi_values.tolist(), s.model.get_state(), s._stepper.steps))  # NaN too
    assert step(2 * H, h) == 1
    assert repr((s._fmi_values.tolist(), s.model.get_state(), s._stepper.steps)) == before


@pytest.mark.parametrize("cls, bad", [
    (HydraulicPowerUnit, {"q_dipper": math.nan}), (HydraulicPowerUnit, {"q_boom": math.inf}),
    (HydraulicPowerUnit, {"q_boom": 1e308, "q_bucket": 1e308}),
    (HydraulicPowerUnit, {"p_cmd": 150e5}), (BackhoeMechanics, {"f_tool_y": math.nan}),
    (BackhoeMechanics, {"f_boom": 2e7}), (BackhoeMechanics, {"f_dipper": -math.inf})],
    ids=["pump_nan", "pump_inf", "pump_sum_overflows", "pump_new_set_point", "arm_nan",
         "arm_beyond_max_force", "arm_inf"])
def test_the_pump_and_arm_steppers_decline_anything_but_the_usual_step_and_change_nothing(
        cls, bad, monkeypatch):
    s = _slave(cls, True, monkeypatch)
    step = s._fmi_stepper()
    assert s.do_step(0.0, H)
    assert step(H, H) == 0
    _put(s, **bad)
    before = repr((s._fmi_values.tolist(), s.model.get_state(), s._stepper.steps))
    assert step(2 * H, H) == 1
    assert repr((s._fmi_values.tolist(), s.model.get_state(), s._stepper.steps)) == before


def test_the_drive_stepper_is_what_a_host_steps(built, monkeypatch):
    """Through the binary in fmpy: after the first step (do_step: it sets the step size) every
    step of a drive is the compiled one; with every call in Python there is none."""
    for python_values in (False, True):
        monkeypatch.setenv("BACKHOE_FMU_PYTHON_VALUES", "1" if python_values else "0")
        name = f"dipper_{python_values}"
        f = Fmu(built[DRIVE_TYPES["dipper"]], name)
        f.init()
        for k in range(50):
            f.set(u=20.0 * math.sin(0.1 * k))
            f.step(k * H, H)
        slaves = [o for o in gc.get_objects()
                  if type(o).__name__ == "DipperDrive" and getattr(o, "instance_name", "") == name]
        assert len(slaves) == 1
        stepper = slaves[0]._stepper
        if python_values:
            assert stepper is None
        else:
            assert stepper is not None and stepper.steps == 49
            assert f.get("x_v") == stepper.st.x_v != 0.0
        f.close()
