"""Our FMUs and system file in an independent co-simulation tool: DNV's libcosim (libcosimpy).

libcosim loads the FMUs with its own FMI importer (FMI Library), reads ``BackhoeSystem``'s SSD
files with its own SSP parser, initialises with its own scheme (every instance in
Initialization Mode at once, outputs read and transferred N times) and steps with its
fixed-step algorithm: all instances step, then all connections are transferred (Jacobi).
Here: single FMUs and pairs against the component models, and every variant parsed; whole
thesis runs against our master and the other hosts are in ``tests/test_hosts.py``.
"""

import math

import pytest

libcosim = pytest.importorskip("libcosimpy")
from libcosimpy.CosimExecution import CosimExecution  # noqa: E402
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level  # noqa: E402
from libcosimpy.CosimObserver import CosimObserver  # noqa: E402
from libcosimpy.CosimSlave import CosimLocalSlave  # noqa: E402

from components.drive import ValveCylinder  # noqa: E402
from components.parameters.hydraulics import drive_params  # noqa: E402
from components.power_unit import PowerUnit  # noqa: E402
from components.trajectory import Trajectory  # noqa: E402
from cosim.core.system import variant_name  # noqa: E402

pytestmark = pytest.mark.fmu
NS = 1_000_000  # 1 ms in ns
log_output_level(CosimLogLevel.WARNING)


def vrefs(path):
    from fmpy import read_model_description

    return {v.name: v.valueReference for v in read_model_description(str(path)).modelVariables}


def test_trajectory_in_libcosim(built):
    ex = CosimExecution.from_step_size(step_size=NS)
    i = ex.add_local_slave(CosimLocalSlave(fmu_path=str(built["Trajectory"]),
                                           instance_name="traj"))
    vr = vrefs(built["Trajectory"])
    ex.string_initial_value(i, vr["profile"], "acceleration")
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    assert ex.simulate_until(target_time=3 * 10**9)
    x, v = obs.last_real_values(slave_index=i, variable_references=[vr["x_ref"], vr["v_ref"]])
    assert (x, v) == pytest.approx(Trajectory("acceleration").evaluate(3.0)[:2], abs=1e-12)


def test_power_unit_and_dipper_drive_coupled_in_libcosim(built):
    ex = CosimExecution.from_step_size(step_size=NS)
    hpu = ex.add_local_slave(CosimLocalSlave(fmu_path=str(built["HydraulicPowerUnit"]),
                                             instance_name="hpu"))
    dip = ex.add_local_slave(CosimLocalSlave(fmu_path=str(built["DipperDrive"]),
                                             instance_name="dipper"))
    vh, vd = vrefs(built["HydraulicPowerUnit"]), vrefs(built["DipperDrive"])
    u, x, f_hold = 5.0, 0.3, -2e4
    ex.real_initial_value(dip, vd["u"], u)
    ex.real_initial_value(dip, vd["x"], x)
    ex.real_initial_value(dip, vd["f_hold"], f_hold)
    ex.connect_real_variables(hpu, vh["p_s"], dip, vd["p_s"])
    ex.connect_real_variables(dip, vd["q_s"], hpu, vh["q_dipper"])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    n = 300
    assert ex.simulate_until(target_time=n * NS)
    got_ps = obs.last_real_values(slave_index=hpu, variable_references=[vh["p_s"]])[0]
    got_pa, got_pb = obs.last_real_values(slave_index=dip,
                                          variable_references=[vd["p_a"], vd["p_b"]])

    # the same Jacobi coupling over the component models; libcosim's initialisation passes
    # the drive's initial supply flow to the power unit (outputs are computed in
    # Initialization Mode), so the unit starts delivering it
    unit, drive = PowerUnit(), ValveCylinder(drive_params("dipper"))
    drive.initialize(p_s=200e5, x=x, force=f_hold, u=u)
    unit.initialize(q_load=drive.q_s)
    for k in range(n):
        p_s, q_s = unit.p_s, drive.q_s
        drive.step(u, p_s, x, 0.0, 1e-3, k * 1e-3)
        unit.step(q_s, 1e-3)
    assert got_ps == pytest.approx(unit.p_s, rel=1e-9)
    assert (got_pa, got_pb) == pytest.approx((drive.p_a, drive.p_b), rel=1e-9)
    assert got_pa > drive_params("dipper").p_floor and math.isfinite(got_pb)


def test_libcosim_reads_every_variant_of_the_system_file(built):
    """libcosim's own SSP parser builds the nine-instance system from each .ssd."""
    from cosim.core.system import instances, runs

    for scenario, controller in runs():
        ex = CosimExecution.from_ssp_file(
            ssp_path=str(built.folder / f"{variant_name(scenario, controller)}.ssd"),
            step_size=NS)
        assert {i.name.decode() for i in ex.slave_infos()} == {i.name for i in instances()}
    ex = CosimExecution.from_ssp_file(ssp_path=str(built["ssp"]), step_size=NS)
    assert ex.simulate_until(target_time=50 * NS)
