"""Controller gains, sensor and trajectory-design parameters (thesis Chapters 5-8, Appendix B).

Every field names its source. Where the thesis prints no value (holding control of the idle
cylinders, the stage timings of the quintic trajectories) the value is our design choice and
the ``source`` says so; the reasoning is in the class docstrings.

Classes
-------
:class:`CommonControlParams`
    Sampling, position sensor, saturation, boom dead-band compensation, holding control and
    the dipper area ratio. Every law's parameter set extends it.
:class:`PParams`, :class:`VffPiHpParams`, :class:`SmcParams`
    The three tracking laws of the dipper (sections 6.2, 6.3, 7.3, eq. 8.1).
:class:`ProfileDesign`
    Design data of an 8-stage quintic trajectory (Chapter 5); :data:`PROFILE_DESIGNS` holds
    the two profiles of Figures 5.2 and 5.3.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ParameterError
from ._validate import Checked, param
from .names import LAW_NAMES, SCENARIO_NAMES

#: Dipper cylinder piston and rod diameters (Table A.1), m.
DIPPER_PISTON_DIAMETER = 0.127
DIPPER_ROD_DIAMETER = 0.063
#: Dipper area ratio alpha = A_B / A_A = 1 - (d_rod / d_piston)^2 (Table A.1), about 0.7539.
DIPPER_AREA_RATIO = 1.0 - (DIPPER_ROD_DIAMETER / DIPPER_PISTON_DIAMETER) ** 2


@dataclass(frozen=True)
class CommonControlParams(Checked):
    """Parameters shared by every control law (the PLC of the rig).

    The holding gain ``kp_hold`` is not in the thesis, which only says the boom, extender and
    bucket are kept at fixed positions while the dipper tracks (section 7.2). We use the P gain
    of section 6.2 (600 %/m): it is a position loop of a few rad/s, far below the drive
    eigenfrequencies of Figure 6.1, and it only has to cancel drift since a closed zero-lap
    valve already locks the cylinder.
    """

    sample_time: float = param(1e-3, "s", "section 7.3.3 (PLC samples at 1 kHz)", gt=0.0)
    position_resolution: float = param(
        1e-4, "m", "section 7.3.3 (position sensors resolve 0.1 mm)", gt=0.0,
        doc="measured strokes are rounded to the nearest multiple of this")
    u_max: float = param(100.0, "%", "valve command range +-100 % (model notes, conventions)",
                         gt=0.0, le=100.0)
    deadband_boom: float = param(
        15.0, "%", "eq. B.9, Figure B.6 (4WRKE dead band +-15 %)", ge=0.0, lt=100.0,
        doc="added with the sign of the boom command; 0 stays 0")
    kp_hold: float = param(600.0, "%/m", "our choice: P gain of section 6.2", ge=0.0,
                           doc="holding P law of boom, extender and bucket")
    area_ratio_dipper: float = param(
        DIPPER_AREA_RATIO, "-", "Table A.1 (dipper piston 127 mm, rod 63 mm)", gt=0.0, le=1.0,
        doc="alpha = A_B/A_A in the load pressure P_L = P_A - alpha P_B (eq. 7.34)")


@dataclass(frozen=True)
class PParams(CommonControlParams):
    """Proportional dipper controller, ``u = kp (x_ref - x_meas)`` (section 6.2)."""

    kp: float = param(600.0, "%/m", "section 6.2 (about 10 dB gain margin)", ge=0.0)


#: Gain factor on Kp and Ki of the VFF-PI-HP controller per scenario: Chapter 8 (introduction)
#: found +20 % better on the large-acceleration trajectory, the computed gains best elsewhere.
VFF_PI_HP_GAIN_SCALE = {"acceleration": 1.2, "progressive": 1.0, "abrupt": 1.0}


@dataclass(frozen=True)
class VffPiHpParams(CommonControlParams):
    """Velocity feed-forward + Tustin PI + high-pass pressure feedback (sections 6.2, 6.3).

    ``khp`` is the gain as implemented on the valve command, i.e. the ratio Khp/KQ of eqs. 6.12
    and 6.19 (Khp = 14.75 divided by the flow-pressure gain KQ gives 8.12e-7); the filter is
    ``u_hp = khp s / (tau_hp s + 1) P_L`` and is subtracted from the command. ``tau_hp`` is
    10/omega_n with omega_n about 40 rad/s, 0.25 s (text after eq. 6.11). The feed-forward
    gains are evaluated at the worst-case operating point (eqs. 6.14-6.17).
    """

    kp: float = param(3200.0, "%/m", "section 6.2 (text after eq. 6.13)", ge=0.0)
    ki: float = param(16000.0, "%/(m s)", "section 6.2 (text after eq. 6.13)", ge=0.0)
    khp: float = param(8.12e-7, "% s/Pa", "eq. 6.12 (Khp/KQ)", ge=0.0)
    tau_hp: float = param(0.25, "s", "text after eq. 6.11 (10/omega_n)", gt=0.0)
    kffp: float = param(248.0, "%/(m/s)", "eq. 6.17 (extending, v_ref > 0)", ge=0.0)
    kffn: float = param(323.0, "%/(m/s)", "eq. 6.16 (retracting, v_ref < 0)", ge=0.0)

    @classmethod
    def for_scenario(cls, scenario: str, **changes) -> VffPiHpParams:
        """The gains the thesis used in a scenario (Kp, Ki x1.2 for "acceleration", Chapter 8)."""
        try:
            scale = VFF_PI_HP_GAIN_SCALE[scenario]
        except KeyError:
            raise ParameterError(
                f"VffPiHpParams: unknown scenario {scenario!r}; known: "
                f"{', '.join(sorted(VFF_PI_HP_GAIN_SCALE))}") from None
        base = cls()
        return base.replace(kp=base.kp * scale, ki=base.ki * scale, **changes)


LAMBDA_PLACEMENTS = ("e", "de", "dde")
"""Where the 3SMC weight lambda may sit: on sgn(e) (eq. 7.30 with gamma = 1, the reading the
derivation supports), on sgn(de/dt) or on sgn(d2e/dt2)."""
SMC_FILTER_READINGS = ("signs", "law")
"""What the reduced-sampling filter of section 7.3.3 decimates: only the signs of the error's
derivatives (``signs``), or the whole law (``law``)."""


@dataclass(frozen=True)
class SmcParams(CommonControlParams):
    """Third-order sliding mode controller on the command derivative (eqs. 7.47, 8.1).

    ``du/dt = -alpha |e|^k (lam sgn(e) + sgn(de) + sgn(dde))`` with ``e = x_meas - x_ref``;
    the signs of de, dde come from the reduced-sampling average filter of length ``n_filter``
    (section 7.3.3, eqs. 7.53/7.54).

    Two readings are selectable (docs/model-notes.md, "Readings"): ``lambda_on`` is the sign
    that ``lam`` weighs (``e``, the reading of eqs. 7.5/7.6/7.30 with gamma = 1; ``de`` or
    ``dde``), and ``filter`` is what the filter decimates: the signs of the derivatives only
    (``signs``), or the whole law, which then integrates ``n_filter`` samples' worth of
    ``du/dt`` every ``n_filter`` samples and holds the command in between (``law``).
    """

    alpha: float = param(20000.0, "%/(s m^k)", "Chapter 8 (text after eq. 8.1)", ge=0.0)
    lam: float = param(0.5, "-", "Chapter 8 (text after eq. 8.1)", ge=0.0)
    k: float = param(1.0, "-", "eq. 8.1 (0 < k <= 1), Chapter 8 (k = 1)", gt=0.0, le=1.0)
    n_filter: int = param(8, "samples", "section 7.3.3 (n = 8 worked on the rig)", ge=1.0)
    lambda_on: str = "e"
    filter: str = "signs"

    def _check_consistency(self) -> None:
        if isinstance(self.n_filter, bool) or int(self.n_filter) != self.n_filter:
            raise ParameterError(
                f"SmcParams.n_filter = {self.n_filter!r} samples is invalid: must be an integer")
        for name, known in (("lambda_on", LAMBDA_PLACEMENTS), ("filter", SMC_FILTER_READINGS)):
            if getattr(self, name) not in known:
                raise ParameterError(f"SmcParams.{name} = {getattr(self, name)!r} is invalid: "
                                     f"expected one of {', '.join(known)}")


@dataclass(frozen=True)
class ProfileDesign(Checked):
    """Design data of an 8-stage quintic dipper trajectory (section 5.2, eqs. 5.1-5.7).

    Stages: 1 accelerate (retracting), 2 cruise, 3 decelerate, 4 pause at ``x_low``,
    5 accelerate (extending), 6 cruise, 7 decelerate, 8 pause at ``x_high``. Accelerating and
    decelerating stages go from rest to the cruise speed with zero acceleration at both ends;
    with that the quintic of eqs. 5.2-5.7 has a velocity ``V (3 s^2 - 2 s^3)`` (``s`` the
    stage's normalised time), peak acceleration ``1.5 V/T`` and peak jerk ``6 V/T^2`` at the
    stage ends. Cruise durations follow from the stroke; stage 5 starts at ``t_extend``.
    The thesis does not print the timings: the values in :data:`PROFILE_DESIGNS` are ours.
    """

    x_high: float = param(0.5, "m", "section 5.2 (extended end of the path)", gt=0.0)
    x_low: float = param(0.05, "m", "section 5.2 (retracted end of the path)", gt=0.0)
    v_retract: float = param(0.158, "m/s", "our design (Figures 5.2/5.3)", gt=0.0)
    t_acc_retract: float = param(1.0, "s", "our design", gt=0.0)
    t_dec_retract: float = param(1.0, "s", "our design", gt=0.0)
    v_extend: float = param(0.158, "m/s", "our design (Figures 5.2/5.3)", gt=0.0)
    t_acc_extend: float = param(1.0, "s", "our design", gt=0.0)
    t_dec_extend: float = param(1.0, "s", "our design", gt=0.0)
    t_extend: float = param(6.0, "s", "our design (start of stage 5)", gt=0.0)
    duration: float = param(12.0, "s", "our design (end of stage 8)", gt=0.0)

    def cruise_times(self) -> tuple[float, float]:
        """Durations of stages 2 and 6 (s) so that each motion covers ``x_high - x_low``."""
        stroke = self.x_high - self.x_low
        t_r = stroke / self.v_retract - 0.5 * (self.t_acc_retract + self.t_dec_retract)
        t_e = stroke / self.v_extend - 0.5 * (self.t_acc_extend + self.t_dec_extend)
        return t_r, t_e

    def _check_consistency(self) -> None:
        name = type(self).__name__
        if self.x_low >= self.x_high:
            raise ParameterError(f"{name}.x_low = {self.x_low} m is invalid: must be < x_high "
                                 f"= {self.x_high} m")
        t_r, t_e = self.cruise_times()
        for field, t_c in (("v_retract", t_r), ("v_extend", t_e)):
            if t_c <= 0.0:
                raise ParameterError(
                    f"{name}.{field} = {getattr(self, field)} m/s is invalid: the ramps alone "
                    f"cover the stroke (cruise time {t_c:.4g} s, must be > 0)")
        end_retract = self.t_acc_retract + t_r + self.t_dec_retract
        if self.t_extend <= end_retract:
            raise ParameterError(
                f"{name}.t_extend = {self.t_extend} s is invalid: must be > the end of the "
                f"retraction, {end_retract:.6g} s")
        end_extend = self.t_extend + self.t_acc_extend + t_e + self.t_dec_extend
        if self.duration <= end_extend:
            raise ParameterError(
                f"{name}.duration = {self.duration} s is invalid: must be > the end of the "
                f"extension, {end_extend:.6g} s")


#: Profile 1, large acceleration of heavy duty (Figure 5.2, 12 s): 0.158 m/s both ways with
#: 1 s ramps, so peak |a| = 0.237 m/s^2 (Figure 5.2 axis +-0.4) and peak jerk 6 * 0.158 = 0.948
#: m/s^3 (section 7.2: 0.9481); extension flow 0.158 A_A = 2.0e-3 m^3/s, 83 % of the pump's
#: 2.42e-3 (section 5.3.1: near the pump limit when extending).
ACCELERATION_DESIGN = ProfileDesign()

#: Profile 2, progressive load and abrupt disturbance (Figure 5.3, 20 s): a slow retraction at
#: 0.06 m/s (Figure 5.3 velocity axis down to -0.1 only; P-controller valve output of Figures
#: 8.5/8.8 down to -20 %: 0.06 * KFFN = 19 %), a quick start of the return (Figure 5.3
#: acceleration axis up to +0.6 but down to -0.2 only; Chapter 8.4 names the large acceleration
#: at the start of the return) at 0.15 m/s, with 0.5 s ramp (peak 0.45 m/s^2, jerk 3.6 m/s^3)
#: and a gentle 1.5 s stop (0.15 m/s^2). No profile with |v| <= 0.2 m/s and an acceleration
#: peak above 0.4 m/s^2 can keep the jerk near 0.95 m/s^3, so that figure belongs to profile 1.
PROGRESSIVE_DESIGN = ProfileDesign(
    v_retract=0.06, t_acc_retract=1.0, t_dec_retract=1.0,
    v_extend=0.15, t_acc_extend=0.5, t_dec_extend=1.5,
    t_extend=12.0, duration=20.0,
)

#: Profile name -> design. "abrupt" uses the same trajectory as "progressive" (Figure 5.3).
PROFILE_DESIGNS: dict[str, ProfileDesign] = {
    "acceleration": ACCELERATION_DESIGN,
    "progressive": PROGRESSIVE_DESIGN,
    "abrupt": PROGRESSIVE_DESIGN,
}

def law_params(law: str, scenario: str = "progressive", **changes) -> CommonControlParams:
    """The parameters the thesis used for control law ``law`` in ``scenario`` (Chapter 8).

    The one table of controller gains: the VFF-PI-HP gains are scaled per scenario
    (:data:`VFF_PI_HP_GAIN_SCALE`), P and 3SMC use the same gains everywhere. ``changes``
    override fields (e.g. ``sample_time``). A bad name raises :class:`ParameterError`.
    """
    if scenario not in SCENARIO_NAMES:
        raise ParameterError(f"unknown scenario {scenario!r}; expected one of "
                             f"{', '.join(SCENARIO_NAMES)}")
    key = str(law).lower()
    if key == "p":
        return PParams(**changes)
    if key == "vff-pi-hp":
        return VffPiHpParams.for_scenario(scenario, **changes)
    if key == "3smc":
        return SmcParams(**changes)
    raise ParameterError(f"unknown control law {law!r}; expected one of {', '.join(LAW_NAMES)}")


__all__ = [
    "ACCELERATION_DESIGN",
    "DIPPER_AREA_RATIO",
    "LAMBDA_PLACEMENTS",
    "LAW_NAMES",
    "PROFILE_DESIGNS",
    "PROGRESSIVE_DESIGN",
    "SCENARIO_NAMES",
    "SMC_FILTER_READINGS",
    "VFF_PI_HP_GAIN_SCALE",
    "CommonControlParams",
    "PParams",
    "ProfileDesign",
    "SmcParams",
    "VffPiHpParams",
    "law_params",
]
