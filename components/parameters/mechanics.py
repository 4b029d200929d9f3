"""Arm geometry, link masses, friction and end stops of the CASE 580 backhoe arm.

Sources: Table 2.1 (DH parameters), Figure A.1 (fixed lengths in mm), Table A.1 (cylinders),
eqs. A.12-A.15 (centres of mass, inertias), eqs. A.16-A.24 (linkage lengths and angles),
Tables C.4-C.7 (final masses and friction), and the readings of ``docs/model-notes.md``.

Lengths: where Figure A.1 gives a length in mm it is used (``|AO0| = 0.425``, ``|CO1| = 1.220``,
``|FH| = 0.487``, ...); otherwise the two-decimal value of Appendix A.4. With the Figure A.1
lengths the bucket trig chain of eq. A.24 reproduces the leading coefficients of the printed
polynomial eq. A.25 (-10.9, 85.4, -270) to within 1 %, which the two-decimal lengths do not; see
:mod:`components.mechanics.kinematics`.

Cylinder order everywhere: boom, dipper, extender, bucket (index 0..3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import ParameterError
from ._validate import Checked, param
from .names import CYLINDERS


@dataclass(frozen=True)
class GeometryParams(Checked):
    """Fixed lengths and angles of the arm and its cylinder linkages (SI units)."""

    # link 1, boom (Figure A.12, eqs. A.16-A.18)
    AO0: float = param(0.425, "m", "Figure A.1 (A.4 prints 0.43)", gt=0.0)
    BO0: float = param(1.58, "m", "Appendix A.4, Figure A.12", gt=0.0)
    phi01_plus_phi03: float = param(1.57, "rad", "A.4: phi01 = 1.38, phi03 = 0.19", gt=0.0,
                                    doc="Psi1 = pi - (phi01 + phi03) of eq. A.17")
    O0O1: float = param(2.39, "m", "Figure A.1: |CO0| + |CO1| = 1.170 + 1.220 (C on O0O1)",
                        gt=0.0, doc="a1 of Table 2.1")
    # link 2, dipper (Figure A.13, eqs. A.19-A.21)
    CO1: float = param(1.220, "m", "Figure A.1, A.4", gt=0.0)
    DO1: float = param(0.350, "m", "Figure A.1, A.4", gt=0.0)
    # link 3, extender (eq. A.22)
    O2O3_min: float = param(2.00, "m", "eq. A.22", gt=0.0, doc="d3 at zero extender stroke")
    # link 4, bucket linkage (Figure A.15, eq. A.24)
    EH: float = param(1.63, "m", "A.4", gt=0.0)
    FH: float = param(0.487, "m", "Figure A.1 (A.4 prints 0.48)", gt=0.0)
    HO3: float = param(0.185, "m", "Figure A.1 (A.4 prints 0.18)", gt=0.0)
    FI: float = param(0.380, "m", "Figure A.1, A.4", gt=0.0)
    IO3: float = param(0.375, "m", "Figure A.1 (A.4 prints 0.36)", gt=0.0)
    IO4: float = param(1.133, "m", "Figure A.1 (A.4 prints 1.13)", gt=0.0)
    O3O4: float = param(0.902, "m", "Figure A.1 (A.4 prints 0.90); -a4 of Table 2.1", gt=0.0)
    phiH1: float = param(0.12, "rad", "A.4", ge=0.0)
    theta4_offset: float = param(1.5 * math.pi, "rad", "eq. A.24 (3*pi/2, '3pi' lost in text)",
                                 doc="theta4 = offset - (phi31 + phi32 + phi33)")
    # cylinder minimum lengths (Table A.1) and strokes
    AB_min: float = param(1.170, "m", "Table A.1 boom length, eq. A.18", gt=0.0)
    CD_min: float = param(0.930, "m", "Table A.1 dipper length, eq. A.21", gt=0.0)
    EF_min: float = param(1.185, "m", "Table A.1 bucket length (A.24 prints 1.19)", gt=0.0)
    stroke_boom: float = param(0.842, "m", "Table A.1", gt=0.0)
    stroke_dipper: float = param(0.583, "m", "Table A.1", gt=0.0)
    stroke_extender: float = param(1.068, "m", "Table A.1", gt=0.0)
    stroke_bucket: float = param(0.872, "m", "Table A.1", gt=0.0)

    @property
    def strokes(self) -> tuple[float, float, float, float]:
        """Cylinder strokes of Table A.1 in cylinder order (m)."""
        return (self.stroke_boom, self.stroke_dipper, self.stroke_extender, self.stroke_bucket)

    @property
    def boom_singular_stroke(self) -> float:
        """Boom stroke (m) at which A, O0 and B are collinear and the lever arm vanishes."""
        return self.AO0 + self.BO0 - self.AB_min

    def _check_consistency(self) -> None:
        if self.boom_singular_stroke <= 0.1:
            raise ParameterError(
                f"GeometryParams: |AO0| + |BO0| - |AB|min = {self.boom_singular_stroke} m "
                "leaves no usable boom stroke")
        if self.EF_min + self.stroke_bucket >= self.EH + self.FH:
            raise ParameterError(
                "GeometryParams: bucket triangle E-F-H degenerates within the stroke "
                f"(|EF|max = {self.EF_min + self.stroke_bucket} m >= |EH| + |FH|)")


@dataclass(frozen=True)
class MassParams(Checked):
    """Link masses (Appendix C), centres of mass and inertias (Appendix A.3).

    Centres of mass are in the DH frame of their link (eqs. A.12-A.15): CM1 in frame 1,
    CM2 along z2 of frame 2, CM3 in frame 3, CM4 in frame 4 as the polynomials of eq. A.15 in the
    bucket stroke ``xp4`` (Table C.4's constant -0.6089 is outside the search range of Table C.1
    and is not used, see docs/model-notes.md). Table C.1 prints the linear x-coefficient as
    +0.0648 where eq. A.15 prints -0.065; the A.15 sign is kept: it spans 0.855 -> 0.70 m over
    the stroke, which fills the 0.7-0.9 m axis of Figure A.9, while +0.0648 would stay within
    0.79-0.86 m.
    Inertias are about the centre of mass, about the joint axes (parallel to z0); they are the
    CAD values of Appendix A.3, not rescaled to the Appendix C masses.
    """

    m1: float = param(508.0, "kg", "Table C.6", gt=0.0)
    m2: float = param(312.5, "kg", "Table C.5", gt=0.0)
    m3: float = param(149.0, "kg", "Table C.7 (printed 'm1')", gt=0.0)
    m4: float = param(213.0, "kg", "Table C.4", gt=0.0)
    cm1_x: float = param(-1.07, "m", "eq. A.12")
    cm1_y: float = param(0.01, "m", "eq. A.12")
    cm2_z: float = param(0.68, "m", "eq. A.13 (along z2)")
    cm3_x: float = param(0.14, "m", "eq. A.14")
    cm3_y: float = param(0.91, "m", "eq. A.14")
    cm4_x0: float = param(0.855, "m", "eq. A.15 (Table C.1: 0.8553)")
    cm4_x1: float = param(-0.065, "m/m", "eq. A.15 (Table C.1 prints +0.0648)")
    cm4_x2: float = param(-0.223, "1/m", "eq. A.15")
    cm4_y0: float = param(-0.257, "m", "eq. A.15")
    cm4_y1: float = param(0.3917, "m/m", "eq. A.15")
    cm4_y2: float = param(-0.308, "1/m", "eq. A.15")
    I1: float = param(129.96, "kg m^2", "eq. A.12", ge=0.0)
    I2: float = param(74.44, "kg m^2", "eq. A.13", ge=0.0)
    I3: float = param(67.80, "kg m^2", "eq. A.14", ge=0.0)
    I4: float = param(70.0, "kg m^2", "eq. A.15 (constant value chosen in A.3)", ge=0.0)
    g: float = param(9.81, "m/s^2", "standard gravity", ge=0.0)


@dataclass(frozen=True)
class CylinderFriction(Checked):
    """Friction of one cylinder, eq. 7.39 as read in docs/model-notes.md.

    ``F_f = B v + tanh(v/c2) (F_c + F_s exp(-|v|/c1))``. ``c2`` is not in the thesis: 2 mm/s is
    chosen. It is below the Stribeck velocities of the dipper (5.1 mm/s), extender (10.1 mm/s)
    and bucket (50 mm/s) and comparable to the boom's (1.1 mm/s), and 1-2 % of the scenario
    speeds (0.1-0.2 m/s), so the friction is Coulomb-like where the thesis model is, while
    staying smooth. The integrator treats its slope implicitly, so it is stable at rest with
    the 1 ms step; with 1 mm/s the internal-step sensitivity over the dipper trajectory was
    1.4 um (above the 1 um accuracy target of the integration tests), with 2 mm/s it is
    0.34 um (see :mod:`components.mechanics.integration`). Below ``c2`` the model creeps instead of
    sticking: an unbalanced force ``F < F_c + F_s`` gives ``v ~ c2 atanh(F/(F_c + F_s))``.
    """

    B: float = param(0.0, "N s/m", "Tables C.4-C.7", ge=0.0)
    Fc: float = param(0.0, "N", "Tables C.4-C.7", ge=0.0)
    Fs: float = param(0.0, "N", "Tables C.4-C.7", ge=0.0)
    c1: float = param(0.01, "m/s", "Tables C.4-C.7 (Stribeck velocity)", gt=0.0)
    c2: float = param(2e-3, "m/s", "chosen, model notes eq. 7.39 (tanh smoothing)",
                      gt=0.0)


BOOM_FRICTION = CylinderFriction(B=19722.0, Fc=2733.0, Fs=33332.0, c1=0.0011)
DIPPER_FRICTION = CylinderFriction(B=95889.0, Fc=0.0, Fs=17700.0, c1=0.0051)
EXTENDER_FRICTION = CylinderFriction(B=21740.0, Fc=5600.0, Fs=1750.0, c1=0.0101)
BUCKET_FRICTION = CylinderFriction(B=34133.0, Fc=0.0, Fs=4166.0, c1=0.05)
NO_FRICTION = CylinderFriction(B=0.0, Fc=0.0, Fs=0.0)


@dataclass(frozen=True)
class EndStopParams(Checked):
    """One-sided spring-damper end stops at both ends of every stroke (chosen, not in thesis).

    The stop of cylinder ``i`` acts below ``lower`` (0, fully retracted) and above
    ``stop_upper[i]``: ``F = max(0, k*p + c_i*dp/dt)`` pushing back (``p`` the penetration),
    never pulling. The upper stops are the strokes of Table A.1 except the boom, whose upper
    stop is ``boom_upper``: with the Appendix A lengths the boom linkage becomes singular
    (A, O0, B collinear) at ``|AO0| + |BO0| - |AB|min = 0.835 m`` < 0.842 m, and its lever arm
    is already down to the retracted-end value (0.13 m) at 0.80 m.

    ``k = 1e8 N/m`` keeps the static penetration under the largest hydraulic force (boom
    piston at 250 bar, 3.2e5 N) at about 3 mm, inside the 10 mm ``margin`` of the valid range.
    The cylinder-space mass seen by a stop ranges from 362 kg (extender) to 6e5 kg (boom near
    its upper stop), so one damping constant cannot fit all: the damping is set from the
    current diagonal mass, ``c_i = 2 zeta sqrt(k M_ii(x))`` with ``zeta = 0.7``, and ramps
    in over the first ``ramp`` = 0.5 mm of penetration so the force has no jump at contact; a
    boom hitting its stop at 0.15 m/s then penetrates about 3 mm and does not bounce off. The
    integrator treats ``k`` and ``c_i`` implicitly, so the stops are stable at the 1 ms step.
    """

    k: float = param(1e8, "N/m", "chosen", gt=0.0)
    zeta: float = param(0.7, "-", "chosen (damping ratio on the diagonal mass)", ge=0.0)
    lower: float = param(0.0, "m", "Table A.1 (fully retracted)")
    boom_upper: float = param(0.80, "m", "chosen below the boom singularity, see docstring", gt=0.0)
    margin: float = param(0.01, "m", "chosen: valid range beyond the stops", gt=0.0)
    ramp: float = param(
        5e-4, "m", "chosen: damping ramp-in depth", gt=0.0,
        doc="The damping grows linearly over the first `ramp` of penetration, so the stop "
            "force is continuous at contact (an implicit solver cannot step over a jump).",
    )


@dataclass(frozen=True)
class IntegrationParams(Checked):
    """Internal fixed sub-stepping of :meth:`components.mechanics.Arm.step`."""

    max_substep: float = param(1e-3, "s", "chosen, see components.mechanics.integration",
                               gt=0.0, le=0.01)


@dataclass(frozen=True)
class ArmParams(Checked):
    """All parameters of the arm mechanics (defaults: thesis values and documented choices)."""

    geometry: GeometryParams = field(default_factory=GeometryParams)
    mass: MassParams = field(default_factory=MassParams)
    friction: tuple[CylinderFriction, CylinderFriction, CylinderFriction, CylinderFriction] = (
        BOOM_FRICTION, DIPPER_FRICTION, EXTENDER_FRICTION, BUCKET_FRICTION)
    end_stops: EndStopParams = field(default_factory=EndStopParams)
    integration: IntegrationParams = field(default_factory=IntegrationParams)

    def _check_consistency(self) -> None:
        for name, kind in (("geometry", GeometryParams), ("mass", MassParams),
                           ("end_stops", EndStopParams), ("integration", IntegrationParams)):
            if not isinstance(getattr(self, name), kind):
                raise ParameterError(f"ArmParams.{name} must be a {kind.__name__}")
        fr = self.friction
        if (not isinstance(fr, tuple) or len(fr) != 4
                or not all(isinstance(f, CylinderFriction) for f in fr)):
            raise ParameterError("ArmParams.friction must be a tuple of 4 CylinderFriction "
                                 "(boom, dipper, extender, bucket)")
        upper = self.stop_upper
        for i, name in enumerate(CYLINDERS):
            if not self.end_stops.lower < upper[i]:
                raise ParameterError(f"ArmParams: {name} end stops: lower "
                                     f"{self.end_stops.lower} m >= upper {upper[i]} m")
        if self.end_stops.boom_upper + self.end_stops.margin >= self.geometry.boom_singular_stroke:
            raise ParameterError(
                f"ArmParams: boom end stop {self.end_stops.boom_upper} m + margin reaches the "
                f"boom singularity at {self.geometry.boom_singular_stroke:.4f} m")
        if self.end_stops.lower - self.end_stops.margin <= -self.geometry.AB_min / 2:
            raise ParameterError("ArmParams: lower end stop minus margin is unphysical")

    def without_friction(self) -> ArmParams:
        """A copy with all friction set to zero (for energy checks)."""
        return self.replace(friction=(NO_FRICTION,) * 4)

    @property
    def stop_upper(self) -> tuple[float, float, float, float]:
        """Upper end-stop strokes (m) in cylinder order."""
        s = self.geometry.strokes
        return (min(self.end_stops.boom_upper, s[0]), s[1], s[2], s[3])

    @property
    def valid_range(self) -> tuple[tuple[float, float], ...]:
        """Valid stroke interval (m) per cylinder: the end stops widened by ``margin``."""
        lo = self.end_stops.lower - self.end_stops.margin
        return tuple((lo, u + self.end_stops.margin) for u in self.stop_upper)


@dataclass(frozen=True)
class ChainParams(Checked):
    """Progressive load of Section 5.1: a heavy chain hanging from the tool point (chosen).

    The thesis gives neither mass nor length. Chosen: a 3.5 m chain of 30 kg/m (105 kg, a
    heavy short-link chain), its free end lying on the ground. The lifted length is the tool
    height above ground, so the lifted weight grows with it: from 35 N at dipper stroke 0.5 m
    (tool 0.12 m above ground) to 0.95 kN at 0.05 m (3.22 m), the span of the Chapter 5 dipper
    motion - the chain (1.03 kN in all) is never lifted completely. ``ground_y`` places the
    ground in the base frame (O0 about 1 m above ground; chosen, not in the thesis).
    """

    density: float = param(30.0, "kg/m", "chosen (Section 5.1 gives no value)", gt=0.0)
    length: float = param(3.5, "m", "chosen", gt=0.0)
    ground_y: float = param(-1.0, "m", "chosen: ground 1 m below O0")
    g: float = param(9.81, "m/s^2", "standard gravity", gt=0.0)


@dataclass(frozen=True)
class PalletParams(Checked):
    """Abrupt disturbance of Section 5.1: a 250 kg pallet on a leash from the tool point.

    The leash is massless and tension-only: ``T = max(0, k s + c ds/dt)`` for stretch
    ``s = (y_tool - y_pallet) - rest_length > 0``, else 0. ``k = 2e5 N/m`` (a short polyester
    round sling of about 2 m; static stretch ``m g / k = 12 mm``; pallet-on-leash frequency
    28 rad/s, below the 30-70 rad/s of the dipper drive, Figure 6.1), ``c = 700 N s/m``
    (5 % of critical). The pallet moves vertically only (pendulum swing neglected), rests on
    the ground with its leash eye ``eye_height`` above it, and lands without bounce. The rest
    length is set so that it lifts off when the tool is ``lift_height`` = 2 m above ground:
    ``rest_length = lift_height - eye_height - m g / k``.
    """

    mass: float = param(250.0, "kg", "Section 5.1", gt=0.0)
    k: float = param(2e5, "N/m", "chosen", gt=0.0)
    c: float = param(700.0, "N s/m", "chosen (5 % of critical)", ge=0.0)
    lift_height: float = param(2.0, "m", "Section 5.1 (about 2 m above ground)", gt=0.0)
    eye_height: float = param(0.15, "m", "chosen (pallet height)", ge=0.0)
    ground_y: float = param(-1.0, "m", "chosen: ground 1 m below O0")
    g: float = param(9.81, "m/s^2", "standard gravity", gt=0.0)
    max_substep: float = param(5e-4, "s", "chosen (RK4; 28 rad/s leash, 141 rad/s contact)",
                               gt=0.0)
    ground_k: float = param(5e6, "N/m", "chosen: 0.5 mm static compression, 141 rad/s",
                            gt=0.0)
    ground_zeta: float = param(1.0, "-", "chosen: critically damped contact (no bounce)",
                               ge=0.0)
    ground_ramp: float = param(5e-4, "m", "chosen: contact damping ramp-in depth", gt=0.0)

    @property
    def rest_length(self) -> float:
        """Unstretched leash length (m)."""
        return self.lift_height - self.eye_height - self.mass * self.g / self.k

    def _check_consistency(self) -> None:
        if self.rest_length <= 0.0:
            raise ParameterError(f"PalletParams: leash rest length {self.rest_length} m <= 0")
