"""Hydraulic parameters of the rig: fluid, power unit, valves, cylinders and the four drives.

Sources (the thesis, cited in full in ``docs/model-notes.md``, which also lists its errata and the
readings used here):

- cylinder dimensions: Table A.1;
- initial volumes, air content, leakage and valve coefficient gains: Tables 3.1-3.4
  (the second "VA0" row of each table is the B-side volume ``V_B0`` at ``x_p = 0``);
- valve flow coefficients, spool transfer functions, dead band: Appendix B (eqs. B.6-B.13);
- power unit: section 2.4 (eqs. 2.46-2.50) and Table 3.5, with the reading documented on
  :class:`PowerUnitParams`.

All values SI; valve command and spool position in percent of full stroke.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import ParameterError
from ._validate import Checked, param
from .names import CYLINDERS

BAR = 1.0e5
"""One bar in Pa."""
LPM = 1.0e-3 / 60.0
"""One litre per minute in m^3/s."""


def flow_coefficient(q_nom: float, dead_band: float = 0.0, dp_land: float = 5 * BAR) -> float:
    """Valve flow coefficient ``K_A`` in m^3/(s*sqrt(Pa)*%) from the datasheet nominal flow.

    The nominal flow ``q_nom`` (m^3/s) is rated at a 10 bar valve drop, i.e. 5 bar per land
    (eq. B.7); with a dead band the linear flow range starts at ``dead_band`` % (eqs. B.10-B.12):
    ``K_A = q_nom / ((100 - dead_band) * sqrt(dp_land))``.

    >>> round(flow_coefficient(100 * LPM) * 1e8, 3)   # 4WRTE, eq. B.7
    2.357
    >>> round(flow_coefficient(100 * LPM, 15.0) * 1e8, 3)   # 4WRKE, eq. B.12
    2.773
    """
    return q_nom / ((100.0 - dead_band) * math.sqrt(dp_land))


@dataclass(frozen=True)
class FluidParams(Checked):
    """Effective bulk modulus with entrained air, eqs. 2.43-2.45."""

    eps_air: float = param(0.05, "-", "Tables 3.1-3.4 (air content ratio at p_atm)", gt=0.0, lt=1.0)
    beta_fluid: float = param(1.0e9, "Pa", "section 2.3.1 (pure-oil bulk modulus)", gt=0.0)
    c_ad: float = param(1.4, "-", "eq. 2.44 (adiabatic constant of air)", gt=0.0)
    p_atm: float = param(1.0e5, "Pa", "eq. 2.44 (P0, atmospheric pressure)", gt=0.0)
    p_abs_min: float = param(
        1.0e3, "Pa", "model notes (floor of the absolute pressure in eq. 2.44)", gt=0.0,
        doc="The bulk-modulus formula uses max(p + p_atm, p_abs_min) so it never divides by 0.",
    )


@dataclass(frozen=True)
class SpoolParams(Checked):
    """Spool dynamics ``x_v = G(s) u``: optional first-order lag, second-order, pure delay.

    ``G(s) = exp(-T s) / (s/(2 pi f1) + 1) * w^2 / (s^2 + 2 zeta w s + w^2)``, ``w = 2 pi f2``
    (eqs. B.6, B.8, B.13). ``f1 = 0`` means no first-order factor. Unity static gain.
    """

    f1: float = param(0.0, "Hz", "Appendix B (first-order corner; 0 = none)", ge=0.0)
    f2: float = param(75.0, "Hz", "Appendix B (second-order natural frequency)", gt=0.0)
    zeta: float = param(0.6, "-", "Appendix B (second-order damping ratio)", gt=0.0)
    delay: float = param(0.0, "s", "eq. B.8 (pure delay inside the valve)", ge=0.0)


@dataclass(frozen=True)
class ValveParams(Checked):
    """A proportional directional valve (Appendix B) with the tuned gains of Tables 3.1-3.4.

    Orifice flows (the equations after eq. 2.39 as read in docs/model-notes.md)::

        Q_A =  K_A g_A o [sg(o) r(P_S - P_A) + sg(-o) r(P_A)]
        Q_B = -K_A sigma g_B o [sg(o) r(P_B) + sg(-o) r(P_S - P_B)]

    with ``o`` the spool opening in % after the dead band (eq. B.9/Figure B.6) and ``r`` the
    regularised signed square root of :func:`components.valve.signed_sqrt`.
    """

    name: str = "4WRTE"
    k_a: float = param(flow_coefficient(100 * LPM), "m^3/(s*sqrt(Pa)*%)", "eq. B.7", gt=0.0)
    sigma: float = param(0.5, "-", "Appendix B / model notes (K_B/K_A)", gt=0.0, le=1.0)
    gain_a: float = param(1.0, "-", "Tables 3.1-3.4 (A-side valve coefficient gain)", gt=0.0)
    gain_b: float = param(1.0, "-", "Tables 3.1-3.4 (B-side valve coefficient gain)", gt=0.0)
    dead_band: float = param(0.0, "%", "Figure B.6 (spool overlap)", ge=0.0, lt=100.0)
    p_transition: float = param(
        1.0 * BAR, "Pa", "model notes (square-root regularisation)", gt=0.0,
        doc="Below this pressure drop the orifice law is a smooth odd cubic with finite slope.",
    )
    command_delay: float = param(
        0.0, "s", "section 3.2 (34-40 ms added to match step tests; 0 in control scenarios)",
        ge=0.0,
    )
    spool: SpoolParams = field(default_factory=SpoolParams)

    def _check_consistency(self) -> None:
        if not isinstance(self.spool, SpoolParams):
            raise ParameterError(f"ValveParams.spool must be a SpoolParams, got {self.spool!r}")


@dataclass(frozen=True)
class CylinderParams(Checked):
    """An asymmetric cylinder (Table A.1) with its hose volumes and leakage (Tables 3.1-3.4).

    ``V_A = V_A0 + A_A x_p`` and ``V_B = V_B0 - A_B x_p`` (eqs. 2.40, 2.41), both kept above
    ``v_min`` (the boom's ``V_B0`` of Table 3.1 is smaller than ``A_B`` times its stroke).
    """

    piston_diameter: float = param(0.127, "m", "Table A.1", gt=0.0)
    rod_diameter: float = param(0.063, "m", "Table A.1", gt=0.0)
    stroke: float = param(0.583, "m", "Table A.1", gt=0.0)
    v_a0: float = param(1.2e-3, "m^3", "Tables 3.1-3.4 (A-side volume at x_p = 0)", gt=0.0)
    v_b0: float = param(6.5e-3, "m^3", "Tables 3.1-3.4 (B-side volume at x_p = 0)", gt=0.0)
    c_leak: float = param(4e-14, "m^3/(Pa*s)", "Tables 3.1-3.4 (internal leakage)", ge=0.0)
    v_min: float = param(1.0e-4, "m^3", "model notes (positive minimum chamber volume)", gt=0.0)

    def _check_consistency(self) -> None:
        if self.rod_diameter >= self.piston_diameter:
            raise ParameterError(
                f"CylinderParams.rod_diameter = {self.rod_diameter} m must be smaller than "
                f"piston_diameter = {self.piston_diameter} m"
            )

    @property
    def area_a(self) -> float:
        """Piston-side area ``A_A`` (m^2)."""
        return math.pi / 4.0 * self.piston_diameter**2

    @property
    def area_b(self) -> float:
        """Rod-side annulus area ``A_B`` (m^2)."""
        return math.pi / 4.0 * (self.piston_diameter**2 - self.rod_diameter**2)

    @property
    def area_ratio(self) -> float:
        """``alpha = A_B / A_A`` (-)."""
        return self.area_b / self.area_a


@dataclass(frozen=True)
class DriveParams(Checked):
    """One valve + cylinder drive with its fluid and pressure limits."""

    name: str = "dipper"
    valve: ValveParams = field(default_factory=ValveParams)
    cylinder: CylinderParams = field(default_factory=CylinderParams)
    fluid: FluidParams = field(default_factory=FluidParams)
    p_floor: float = param(
        -0.9e5, "Pa", "model notes (cavitation floor, 0.1 bar absolute)", le=0.0, gt=-1.0e5
    )
    p_ceiling: float = param(350 * BAR, "Pa", "hard pressure ceiling (chosen, valve rating)",
                             gt=0.0)
    p_relief: float = param(
        330 * BAR, "Pa", "port relief cracking pressure (chosen)", gt=0.0,
        doc="Above it a port relief valve opens to tank with relief_conductance.",
    )
    p_anticavitation: float = param(
        -0.5e5, "Pa", "anti-cavitation check valve cracking pressure (chosen)", le=0.0,
        doc="Below it a check valve feeds the chamber from tank with relief_conductance.",
    )
    relief_conductance: float = param(
        2.4e-9, "m^3/(s*Pa)", "chosen: full pump flow (eq. 2.48) at 10 bar override", gt=0.0,
    )

    def _check_consistency(self) -> None:
        for attr, kind in (("valve", ValveParams), ("cylinder", CylinderParams),
                           ("fluid", FluidParams)):
            if not isinstance(getattr(self, attr), kind):
                raise ParameterError(f"DriveParams.{attr} must be a {kind.__name__}")
        if not self.p_floor < self.p_anticavitation < self.p_relief < self.p_ceiling:
            raise ParameterError(
                f"DriveParams {self.name!r}: need p_floor < p_anticavitation < p_relief < "
                f"p_ceiling, got {self.p_floor}, {self.p_anticavitation}, {self.p_relief}, "
                f"{self.p_ceiling} Pa"
            )


SPOOL_4WRTE = SpoolParams(f1=110.0, f2=75.0, zeta=0.6)
"""4WRTE: first order at 110 Hz times second order 75 Hz, zeta 0.6 (eq. B.6)."""
SPOOL_4WRKE = SpoolParams(f1=0.0, f2=75.0, zeta=0.6, delay=0.008)
"""4WRKE: 8 ms delay times second order 75 Hz, zeta 0.6 (eq. B.8)."""
SPOOL_4WREE10 = SpoolParams(f1=30.0, f2=69.0, zeta=0.6)
"""4WREE10: first order at 30 Hz times second order 69 Hz, zeta 0.6 (eq. B.13)."""
SPOOL_4WREE6 = SpoolParams(f1=40.0, f2=90.0, zeta=0.6)
"""4WREE6: not printed in the thesis. Same structure as the 4WREE10 (docs/model-notes.md),
chosen about 30 % faster because the NS6 valve of Figure B.8 is the smaller direct-operated
size; it drives the bucket, which holds still in every thesis scenario."""

VALVE_4WRKE = ValveParams(
    name="4WRKE", k_a=flow_coefficient(100 * LPM, 15.0), sigma=0.5, gain_a=0.9, gain_b=1.0,
    dead_band=15.0, spool=SPOOL_4WRKE,
)
VALVE_4WRTE = ValveParams(
    name="4WRTE", k_a=flow_coefficient(100 * LPM), sigma=0.5, gain_a=1.0, gain_b=1.0,
    spool=SPOOL_4WRTE,
)
VALVE_4WREE10 = ValveParams(
    name="4WREE10", k_a=flow_coefficient(50 * LPM), sigma=1.0, gain_a=1.05, gain_b=1.0,
    spool=SPOOL_4WREE10,
)
VALVE_4WREE6 = ValveParams(
    name="4WREE6", k_a=flow_coefficient(32 * LPM), sigma=1.0, gain_a=1.05, gain_b=1.0,
    spool=SPOOL_4WREE6,
)

DRIVES: dict[str, DriveParams] = {
    # Table 3.1 and Table A.1: boom, 4WRKE
    "boom": DriveParams(
        name="boom", valve=VALVE_4WRKE,
        cylinder=CylinderParams(piston_diameter=0.127, rod_diameter=0.057, stroke=0.842,
                                v_a0=0.98e-3, v_b0=8.3e-3, c_leak=3e-14),
        fluid=FluidParams(eps_air=0.05),
    ),
    # Table 3.2: dipper, 4WRTE
    "dipper": DriveParams(
        name="dipper", valve=VALVE_4WRTE,
        cylinder=CylinderParams(piston_diameter=0.127, rod_diameter=0.063, stroke=0.583,
                                v_a0=1.2e-3, v_b0=6.5e-3, c_leak=4e-14),
        fluid=FluidParams(eps_air=0.04),
    ),
    # Table 3.3: extender, 4WREE10
    "extender": DriveParams(
        name="extender", valve=VALVE_4WREE10,
        cylinder=CylinderParams(piston_diameter=0.076, rod_diameter=0.044, stroke=1.068,
                                v_a0=1.2e-3, v_b0=4.3e-3, c_leak=3e-14),
        fluid=FluidParams(eps_air=0.03),
    ),
    # Table 3.4: bucket, 4WREE6
    "bucket": DriveParams(
        name="bucket", valve=VALVE_4WREE6,
        cylinder=CylinderParams(piston_diameter=0.089, rod_diameter=0.063, stroke=0.872,
                                v_a0=1.4e-3, v_b0=4.1e-3, c_leak=5e-14),
        fluid=FluidParams(eps_air=0.03),
    ),
}
"""The four drives with the thesis parameters (Tables 3.1-3.4, A.1, Appendix B)."""

VERIFICATION_COMMAND_DELAYS = {"boom": 0.035, "dipper": 0.034, "extender": 0.040, "bucket": 0.037}
"""Command delays added in the model verification of section 3.2 (s), the thesis' values.

Each is added to the control signal *in front of* the valve model, so the boom's 35 ms comes on
top of the 8 ms dead time inside the 4WRKE model (eq. B.8, :data:`SPOOL_4WRKE`): 43 ms in all.
Section 3.2 adds every delay to a model that already has the datasheet spool dynamics of
Appendix B and attributes it to what that model misses; and the four values (34-40 ms) are
alike although only the 4WRKE model has a dead time of its own, so whatever their cause, it is
not that dead time (docs/model-notes.md, section 3.2). Not used in the control scenarios,
where the designed loops of Chapter 6 would be unstable with them."""


def drive_params(name: str, **valve_changes) -> DriveParams:
    """The thesis parameter set of drive ``name`` (boom, dipper, extender, bucket).

    Keyword arguments change fields of its valve, e.g. ``drive_params("dipper",
    command_delay=0.034)`` for the section 3.2 verification set.
    """
    try:
        base = DRIVES[name]
    except KeyError:
        raise ParameterError(
            f"unknown drive {name!r}; expected one of {', '.join(CYLINDERS)}"
        ) from None
    if valve_changes:
        base = base.replace(valve=base.valve.replace(**valve_changes))
    return base


def verification_drive_params(name: str) -> DriveParams:
    """Drive ``name`` with the section 3.2 command delay (the step-test verification set)."""
    return drive_params(name, command_delay=VERIFICATION_COMMAND_DELAYS[name])


@dataclass(frozen=True)
class PowerUnitParams(Checked):
    """Hydraulic power unit: variable pump with a pressure compensator (section 2.4, Table 3.5).

    Model::

        Q_P = D_P n_m alpha_s                                   (eq. 2.46)
        P_S' = beta_e(P_S)/V_C (Q_P - Q_V - C_LE P_S + Q_relief)  (eq. 2.46, model notes)
        U = K_P (P_cmd - P_S) + K_I int (P_cmd - P_S) dt          (eq. 2.49 plus integral action)
        alpha'' + 2 zeta_p w_p alpha' + w_p^2 alpha = w_p^2 clip(U, 0, 1)   (eq. 2.50)

    with the swash angle used by the pump clipped to [0, 1].

    Reading of Table 3.5 (a physically defensible, stable set; docs/model-notes.md). As printed -
    ``K_P = 1e-6 1/Pa``, ``w_p = 1.8 Hz``, ``zeta_p = 10``, no integral action, with a leakage
    small enough to reach 200 bar - the linearised pressure loop at 200 bar has a phase margin
    of 0.65 deg and a gain margin of 1 dB (:func:`components.power_unit.loop_margins`), and
    with less leakage (1e-12) it is unstable (-2.9 deg, -6.8 dB); with the printed leakage
    ``C_LE = 10e-10`` the pump cannot even reach 25 bar. A 10 bar droop (``K_P = 1e-6``) over a 3 l
    control volume needs a swash plate of several hundred Hz to be stable, which no pump has.
    A real pressure compensator is a hydraulic-mechanical servo whose stroking piston integrates
    the compensator spool flow, so it holds the set pressure without droop. We therefore model
    it as a PI law with anti-windup and a swash plate of 20 Hz / zeta 0.7 (10-90 % rise about
    15 ms, the order of the stroking times pump makers state), tuned for a 55 deg phase margin
    and 12.5 dB gain margin at a 39 rad/s crossover;
    the leakage is 5e-12 m^3/(Pa s) (6 l/min at 200 bar: pump case drain plus the pilot and
    spool leakage of four servo valves). Table 3.5's values are kept as
    :meth:`thesis_table_3_5` for comparison.
    """

    displacement: float = param(0.1e-3, "m^3/rev", "eq. 2.47 (D_P = 0.1 l/rev)", gt=0.0)
    speed: float = param(1450.0, "rev/min", "eq. 2.47 (motor speed)", gt=0.0)
    v_control: float = param(3.0e-3, "m^3", "Table 3.5 (control volume V_C)", gt=0.0)
    c_leak: float = param(5.0e-12, "m^3/(Pa*s)", "reading of Table 3.5 (see class doc)", ge=0.0)
    k_p: float = param(5.0e-8, "1/Pa", "reading of eq. 2.49 / Table 3.5 (see class doc)", ge=0.0)
    k_i: float = param(4.0e-7, "1/(Pa*s)", "integral action of the compensator (see class doc)",
                       ge=0.0)
    f_swash: float = param(20.0, "Hz", "reading of Table 3.5 (swash-plate eigenfrequency)", gt=0.0)
    zeta_swash: float = param(0.7, "-", "reading of Table 3.5 (swash-plate damping)", gt=0.0)
    p_cmd: float = param(200e5, "Pa", "model notes (eq. 2.49 pressure command, 200 bar)", gt=0.0)
    p_relief: float = param(230e5, "Pa", "main relief valve cracking pressure (chosen)", gt=0.0)
    relief_conductance: float = param(2.4e-9, "m^3/(s*Pa)", "chosen: Q_P,max at 10 bar override",
                                      gt=0.0)
    p_ceiling: float = param(350e5, "Pa", "hard pressure ceiling (chosen)", gt=0.0)
    fluid: FluidParams = field(default_factory=FluidParams)

    def _check_consistency(self) -> None:
        if not isinstance(self.fluid, FluidParams):
            raise ParameterError("PowerUnitParams.fluid must be a FluidParams")
        if not self.p_cmd < self.p_relief < self.p_ceiling:
            raise ParameterError(
                f"PowerUnitParams: need p_cmd < p_relief < p_ceiling, got {self.p_cmd}, "
                f"{self.p_relief}, {self.p_ceiling} Pa"
            )

    @property
    def q_max(self) -> float:
        """Maximum pump flow ``D_P n_m`` (m^3/s), eq. 2.48."""
        return self.displacement * self.speed / 60.0

    @classmethod
    def thesis_table_3_5(cls) -> PowerUnitParams:
        """Table 3.5 as printed (P compensator, 1.8 Hz / zeta 10, C_LE = 10e-10): unstable."""
        return cls(c_leak=10e-10, k_p=1e-6, k_i=0.0, f_swash=1.8, zeta_swash=10.0)
