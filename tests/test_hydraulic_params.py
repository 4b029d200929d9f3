"""Hydraulic parameter sets: thesis values and validation that names the bad field."""

import math

import pytest

from components.drive import ValveCylinder
from components.errors import ParameterError
from components.parameters.hydraulics import (
    CYLINDERS,
    DRIVES,
    LPM,
    CylinderParams,
    DriveParams,
    FluidParams,
    PowerUnitParams,
    ValveParams,
    drive_params,
    flow_coefficient,
    verification_drive_params,
)


def test_flow_coefficients_match_appendix_b():
    # eq. B.7: 100 l/min at 5 bar per land -> 2.36e-8; eq. B.12: 20/17 of it -> 2.7730e-8
    assert DRIVES["dipper"].valve.k_a == pytest.approx(2.36e-8, rel=2e-3)
    assert DRIVES["boom"].valve.k_a == pytest.approx(2.7730e-8, rel=1e-4)
    assert DRIVES["extender"].valve.k_a == pytest.approx(50 * LPM / (100 * math.sqrt(5e5)))
    assert DRIVES["bucket"].valve.k_a == pytest.approx(32 * LPM / (100 * math.sqrt(5e5)))
    assert flow_coefficient(100 * LPM, 15.0) / flow_coefficient(100 * LPM) == pytest.approx(20 / 17)


def test_drive_tables_3_1_to_3_4_and_a_1():
    expected = {  # name: (V_A0, V_B0, eps, C_Le, gain_a, piston, rod, stroke)
        "boom": (0.98e-3, 8.3e-3, 0.05, 3e-14, 0.9, 0.127, 0.057, 0.842),
        "dipper": (1.2e-3, 6.5e-3, 0.04, 4e-14, 1.0, 0.127, 0.063, 0.583),
        "extender": (1.2e-3, 4.3e-3, 0.03, 3e-14, 1.05, 0.076, 0.044, 1.068),
        "bucket": (1.4e-3, 4.1e-3, 0.03, 5e-14, 1.05, 0.089, 0.063, 0.872),
    }
    assert tuple(DRIVES) == CYLINDERS
    for name, (va0, vb0, eps, cl, ga, dp, dr, st) in expected.items():
        d = DRIVES[name]
        c = d.cylinder
        got = (c.v_a0, c.v_b0, d.fluid.eps_air, c.c_leak, d.valve.gain_a)
        assert got == (va0, vb0, eps, cl, ga)
        assert (c.piston_diameter, c.rod_diameter, c.stroke) == (dp, dr, st)
    assert DRIVES["boom"].valve.dead_band == 15.0
    assert DRIVES["boom"].valve.spool.delay == 0.008
    assert DRIVES["dipper"].valve.sigma == 0.5 and DRIVES["extender"].valve.sigma == 1.0


def test_worst_case_volumes_of_eq_6_9():
    c = DRIVES["dipper"].cylinder
    assert c.v_a0 + c.area_a * 0.5 == pytest.approx(7.5e-3, rel=0.01)
    assert c.v_b0 - c.area_b * 0.5 == pytest.approx(1.7e-3, rel=0.02)


def test_verification_set_adds_section_3_2_delays():
    # section 3.2: 35 ms (4WRKE, boom), 34 ms (4WRTE), 40 ms (4WREE10), 37 ms (4WREE6)
    printed = {"boom": 0.035, "dipper": 0.034, "extender": 0.040, "bucket": 0.037}
    for name, delay in printed.items():
        assert verification_drive_params(name).valve.command_delay == delay
        assert drive_params(name).valve.command_delay == 0.0
    # the boom's delay is added in front of its valve model, whose own 8 ms dead time stays
    boom = ValveCylinder(verification_drive_params("boom"))
    assert boom.delay == pytest.approx(0.035 + 0.008)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: CylinderParams(v_a0=-1e-3), "v_a0"),
        (lambda: CylinderParams(v_b0=0.0), "v_b0"),
        (lambda: CylinderParams(piston_diameter=0.0), "piston_diameter"),
        (lambda: ValveParams(gain_a=float("nan")), "gain_a"),
        (lambda: ValveParams(k_a=-1.0), "k_a"),
        (lambda: FluidParams(eps_air=1.5), "eps_air"),
        (lambda: PowerUnitParams(v_control=0.0), "v_control"),
        (lambda: DriveParams(p_ceiling=float("inf")), "p_ceiling"),
        (lambda: DRIVES["dipper"].cylinder.replace(stroke=-0.1), "stroke"),
    ],
)
def test_bad_parameters_name_the_field(make, field):
    with pytest.raises(ParameterError, match=field):
        make()


def test_inconsistent_parameters_are_rejected():
    with pytest.raises(ParameterError, match="rod_diameter"):
        CylinderParams(piston_diameter=0.05, rod_diameter=0.06)
    with pytest.raises(ParameterError, match="p_relief"):
        PowerUnitParams(p_relief=150e5)
    with pytest.raises(ParameterError, match="no field"):
        DRIVES["dipper"].valve.replace(gian_a=1.0)
    with pytest.raises(ParameterError, match="unknown drive 'stick'"):
        drive_params("stick")


def test_parameter_rows_document_unit_and_source():
    rows = CylinderParams.describe()
    assert {r["name"] for r in rows} >= {"v_a0", "v_b0", "c_leak", "stroke"}
    assert all(r["unit"] and r["source"] for r in rows)
