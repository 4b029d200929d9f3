"""Settings: the parameters a user changes per run, one table per component, one builder each.

A *setting* is a named, typed value with a unit and a range that changes a component's
parameter set: a factor on the valve flow gain, the friction of a cylinder, the controller's
sensor resolution. The FMUs declare their settings as FMI parameters of the same name; the
command line (``--set dipper.k_a_scale=0.77``), parameter files and the studies set them by
that name; and the monolithic reference builds its components through the same builder
functions, so that a setting means the same thing on both engines.

Tables (``name -> Setting``) and builders:

- :data:`DRIVE_SETTINGS`, :func:`drive_from_settings`: one valve-cylinder drive;
- :data:`ARM_SETTINGS`, :func:`arm_from_settings`: friction and masses of the arm;
- :data:`CONTROL_SETTINGS`, :func:`control_from_settings`: the PLC's sampling, sensor,
  gains and the readings of the 3SMC law;
- :data:`LOAD_SETTINGS`, :func:`load_params_from_settings`: chain and pallet;
- :data:`POWER_UNIT_SETTINGS`, :func:`power_unit_from_settings`: the pump and compensator.

Settings whose value is a *reading* of the thesis (a value or an equation it does not print
verbatim) say so in their description; ``docs/model-notes.md`` (section "Readings") gives the
argument, the alternatives and their measured effect.

A bad name or value raises :class:`~components.errors.ParameterError` naming the setting and
the value (the checked dataclasses then name the field they would have got).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from ..errors import ParameterError
from .control import LAMBDA_PLACEMENTS, SMC_FILTER_READINGS, CommonControlParams, law_params
from .hydraulics import PowerUnitParams, drive_params
from .mechanics import ArmParams, ChainParams, IntegrationParams, PalletParams
from .names import CYLINDERS


@dataclass(frozen=True)
class Setting:
    """One setting: name, default, unit, description and admissible range or choices.

    ``default`` fixes the type: ``float`` (FMI Real), ``int`` (FMI Integer) or ``str`` (FMI
    String, one of ``choices``). ``low``/``high`` are inclusive bounds (``None``: open);
    ``positive`` excludes 0 as well.
    """

    name: str
    default: float | int | str
    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    positive: bool = False
    choices: tuple[str, ...] = ()

    @property
    def kind(self) -> str:
        """``Real``, ``Integer`` or ``String`` (the FMI type)."""
        if isinstance(self.default, str):
            return "String"
        return "Integer" if isinstance(self.default, int) else "Real"

    def coerce(self, value: Any, owner: str = "") -> float | int | str:
        """``value`` as this setting's type, checked; :class:`ParameterError` names it."""
        where = f"{owner}.{self.name}" if owner else self.name
        kind = self.kind
        if kind == "String":
            if not isinstance(value, str) or value not in self.choices:
                raise ParameterError(f"{where} = {value!r} is invalid: expected one of "
                                     f"{', '.join(self.choices)}")
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{where} = {value!r} is invalid: must be a number "
                                 f"({self.unit or 'no unit'})")
        if kind == "Integer":
            if int(value) != value:
                raise ParameterError(f"{where} = {value!r} is invalid: must be an integer")
            value = int(value)
        else:
            value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{where} = {value!r} is invalid: must be finite")
        unit = f" {self.unit}" if self.unit and self.unit != "1" else ""
        if self.positive and value <= 0:
            raise ParameterError(f"{where} = {value!r}{unit} is invalid: must be > 0")
        if self.low is not None and value < self.low:
            raise ParameterError(f"{where} = {value!r}{unit} is invalid: must be >= {self.low}")
        if self.high is not None and value > self.high:
            raise ParameterError(f"{where} = {value!r}{unit} is invalid: must be <= {self.high}")
        return value


def _table(*settings: Setting) -> dict[str, Setting]:
    return {s.name: s for s in settings}


@contextmanager
def _named(owner: str):
    """Prefix a :class:`ParameterError` raised inside with the component's name."""
    try:
        yield
    except ParameterError as exc:
        if str(exc).startswith(f"{owner}"):
            raise
        raise ParameterError(f"{owner}: {exc}") from None


def check_settings(table: Mapping[str, Setting], values: Mapping[str, Any],
                   owner: str) -> dict[str, Any]:
    """``values`` checked against ``table``: every name known, every value coerced.

    Returns the full set (defaults for what is not given). ``owner`` names the component in
    errors (e.g. the instance ``dipper``).
    """
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ParameterError(f"{owner}: no setting {', '.join(map(repr, unknown))}; known: "
                             f"{', '.join(table)}")
    out = {n: s.default for n, s in table.items()}
    for name, value in values.items():
        out[name] = table[name].coerce(value, owner)
    return out


# --------------------------------------------------------------------------- drives
DRIVE_SETTINGS = _table(
    Setting("command_delay", 0.0, "s",
            "extra pure delay of the valve command (section 3.2 verification: 34-40 ms; 0 in "
            "the control scenarios)", low=0.0, high=1.0),
    Setting("k_a_scale", 1.0, "1",
            "factor on the valve's flow coefficients K_A and K_B (eq. B.7); reading: 1 (the "
            "data-sheet gain), the thesis' own feed-forward gains imply about 0.77 for the "
            "dipper", positive=True, high=10.0),
    Setting("eps_air_scale", 1.0, "1",
            "factor on the air content at atmospheric pressure of Tables 3.1-3.4",
            positive=True, high=10.0),
    Setting("beta_fluid", 1.0e9, "Pa", "bulk modulus of the pure oil (section 2.3.1)",
            positive=True),
    Setting("c_leak_scale", 1.0, "1",
            "factor on the internal leakage coefficient of Tables 3.1-3.4", low=0.0),
    Setting("spool_speed_scale", 1.0, "1",
            "factor on the corner and natural frequencies of the spool dynamics of Appendix B "
            "(eqs. B.6, B.8, B.13): the valve's small-signal response", positive=True,
            high=10.0),
)


def drive_from_settings(drive: str, **settings):
    """The :class:`~components.parameters.hydraulics.DriveParams` of ``drive`` with settings.

    Settings are the names of :data:`DRIVE_SETTINGS`; the defaults give the thesis set
    (Tables 3.1-3.4, A.1, Appendix B).
    """
    s = check_settings(DRIVE_SETTINGS, settings, drive)
    with _named(drive):
        base = drive_params(drive, command_delay=s["command_delay"])
        valve, cyl, fluid = base.valve, base.cylinder, base.fluid
        if s["k_a_scale"] != 1.0:
            valve = valve.replace(k_a=valve.k_a * s["k_a_scale"])
        if s["eps_air_scale"] != 1.0 or s["beta_fluid"] != fluid.beta_fluid:
            fluid = fluid.replace(eps_air=fluid.eps_air * s["eps_air_scale"],
                                  beta_fluid=s["beta_fluid"])
        if s["c_leak_scale"] != 1.0:
            cyl = cyl.replace(c_leak=cyl.c_leak * s["c_leak_scale"])
        if s["spool_speed_scale"] != 1.0:
            sp, k = valve.spool, s["spool_speed_scale"]
            valve = valve.replace(spool=sp.replace(f1=sp.f1 * k, f2=sp.f2 * k))
        return base.replace(valve=valve, cylinder=cyl, fluid=fluid)


# --------------------------------------------------------------------------- arm
_ARM_DEFAULT = ArmParams()
_MASS_FIELDS = ("m1", "m2", "m3", "m4")
_FRICTION_FIELDS = (("b", "B", "N.s/m", "viscous friction coefficient"),
                    ("fc", "Fc", "N", "Coulomb friction force"),
                    ("fs", "Fs", "N", "static (Stribeck) friction force"),
                    ("c1", "c1", "m/s", "Stribeck velocity"))


def _arm_settings() -> dict[str, Setting]:
    rows = []
    for i, c in enumerate(CYLINDERS):
        fr = _ARM_DEFAULT.friction[i]
        for key, field, unit, what in _FRICTION_FIELDS:
            rows.append(Setting(f"{key}_{c}", float(getattr(fr, field)), unit,
                                f"{c} cylinder {what} (eq. 7.39, Tables C.4-C.7)",
                                low=0.0, positive=key == "c1"))
    for i, c in enumerate(CYLINDERS):
        rows.append(Setting(f"mass_{c}", float(getattr(_ARM_DEFAULT.mass, _MASS_FIELDS[i])),
                            "kg", f"mass of the {c} link (m{i + 1}, Tables C.4-C.7)",
                            positive=True))
    return _table(*rows)


ARM_SETTINGS = _arm_settings()


def arm_from_settings(max_substep: float | None = None, **settings) -> ArmParams:
    """The :class:`~components.parameters.mechanics.ArmParams` with settings.

    Settings are the names of :data:`ARM_SETTINGS` (friction ``b_/fc_/fs_/c1_<cylinder>``,
    masses ``mass_<cylinder>``); ``max_substep`` sets the integrator's longest sub-step.
    """
    s = check_settings(ARM_SETTINGS, settings, "arm")
    p = _ARM_DEFAULT
    with _named("arm"):
        friction = tuple(
            fr.replace(**{field: s[f"{key}_{c}"] for key, field, _, _ in _FRICTION_FIELDS})
            for c, fr in zip(CYLINDERS, p.friction, strict=True))
        mass = p.mass.replace(**{m: s[f"mass_{c}"] for m, c in zip(_MASS_FIELDS, CYLINDERS,
                                                                    strict=True)})
        changes: dict[str, Any] = {"friction": friction, "mass": mass}
        if max_substep is not None:
            changes["integration"] = IntegrationParams(max_substep=max_substep)
        return p.replace(**changes)


# --------------------------------------------------------------------------- controller
_COMMON = CommonControlParams()
CONTROL_SETTINGS = _table(
    Setting("sample_time", _COMMON.sample_time, "s", "PLC sample time", positive=True,
            high=1.0),
    Setting("position_resolution", _COMMON.position_resolution, "m",
            "resolution of the position sensors (section 7.3.3: 0.1 mm)", positive=True,
            high=0.01),
    Setting("gain_scale", 1.0, "1",
            "factor on the feedback gains of the law (P: kp; VFF-PI-HP: kp and ki; 3SMC: "
            "alpha)", low=0.0, high=100.0),
    Setting("kff_scale", 1.0, "1",
            "factor on the velocity feed-forward gains of VFF-PI-HP (eqs. 6.14-6.17)",
            low=0.0, high=100.0),
    Setting("smc_lambda", 0.5, "1", "3SMC weight lambda (Chapter 8, eq. 8.1)", low=0.0,
            high=100.0),
    Setting("smc_k", 1.0, "1", "3SMC exponent k on |e| (eq. 8.1, 0 < k <= 1)", positive=True,
            high=1.0),
    Setting("smc_n_filter", 8, "1", "3SMC filter length n in samples (section 7.3.3)",
            low=1, high=1000),
    Setting("smc_lambda_on", "e", "",
            "3SMC: the sign lambda weighs, e, de or dde (reading of eqs. 7.5/7.6/7.30: e)",
            choices=LAMBDA_PLACEMENTS),
    Setting("smc_filter", "signs", "",
            "3SMC: what the reduced-sampling filter decimates, the signs of the derivatives "
            "or the whole law (reading of section 7.3.3: signs)", choices=SMC_FILTER_READINGS),
)


def control_from_settings(law: str, scenario: str = "progressive",
                          **settings) -> CommonControlParams:
    """The parameters of control law ``law`` in ``scenario`` (:func:`law_params`) with settings.

    Settings that belong to another law (``smc_*`` for P, ``kff_scale`` for 3SMC) are checked
    but have no effect.
    """
    s = check_settings(CONTROL_SETTINGS, settings, "ctrl")
    with _named("ctrl"):
        base = law_params(law, scenario, sample_time=s["sample_time"],
                          position_resolution=s["position_resolution"])
        g = s["gain_scale"]
        key = str(law).lower()
        if key == "p":
            return base.replace(kp=base.kp * g)
        if key == "vff-pi-hp":
            f = s["kff_scale"]
            return base.replace(kp=base.kp * g, ki=base.ki * g, kffp=base.kffp * f,
                                kffn=base.kffn * f)
        return base.replace(alpha=base.alpha * g, lam=s["smc_lambda"], k=s["smc_k"],
                            n_filter=s["smc_n_filter"], lambda_on=s["smc_lambda_on"],
                            filter=s["smc_filter"])


# --------------------------------------------------------------------------- loads
LOAD_SETTINGS = _table(
    Setting("chain_density", ChainParams().density, "kg/m",
            "mass per length of the chain (progressive load)", positive=True),
    Setting("pallet_mass", PalletParams().mass, "kg",
            "mass of the pallet (abrupt disturbance, section 5.1: 250 kg)", positive=True),
)


def load_params_from_settings(kind: str, **settings):
    """The parameter set of load ``kind`` with settings (``None`` for ``none``)."""
    s = check_settings(LOAD_SETTINGS, settings, "load")
    with _named("load"):
        if kind == "chain":
            return ChainParams().replace(density=s["chain_density"])
        if kind == "pallet":
            return PalletParams().replace(mass=s["pallet_mass"])
    return None


# --------------------------------------------------------------------------- power unit
_PU_FIELDS = ("p_cmd", "v_control", "c_leak", "k_p", "k_i", "f_swash", "zeta_swash",
              "displacement", "speed", "p_relief")
_PU_DESCRIPTION = {
    "p_cmd": "pressure command of the compensator (eq. 2.49)",
    "v_control": "control volume between pump and valves (Table 3.5)",
    "c_leak": "leakage coefficient of the control volume (reading of Table 3.5)",
    "k_p": "proportional gain of the pressure compensator (reading of eq. 2.49)",
    "k_i": "integral gain of the pressure compensator (stroking-piston integration)",
    "f_swash": "swash-plate eigenfrequency (eq. 2.50, reading of Table 3.5)",
    "zeta_swash": "swash-plate damping ratio (eq. 2.50, reading of Table 3.5)",
    "displacement": "pump displacement per revolution (eq. 2.47)",
    "speed": "motor speed (eq. 2.47)",
    "p_relief": "main relief valve cracking pressure",
}
_PU_UNITS = {"m^3": "m3", "m^3/(Pa*s)": "m3/(Pa.s)", "m^3/rev": "m3/rev", "1/(Pa*s)": "1/(Pa.s)",
             "-": "1"}


def _power_unit_settings() -> dict[str, Setting]:
    d = PowerUnitParams()
    rows = {r["name"]: r for r in PowerUnitParams.describe()}
    out = []
    for name in _PU_FIELDS:
        unit = rows[name]["unit"]
        out.append(Setting(name, float(getattr(d, name)), _PU_UNITS.get(unit, unit),
                           _PU_DESCRIPTION[name], low=0.0,
                           high=d.p_ceiling if name in ("p_cmd", "p_relief") else None))
    return _table(*out)


POWER_UNIT_SETTINGS = _power_unit_settings()


def power_unit_from_settings(**settings) -> PowerUnitParams:
    """The :class:`~components.parameters.hydraulics.PowerUnitParams` with settings."""
    s = check_settings(POWER_UNIT_SETTINGS, settings, "hpu")
    with _named("hpu"):
        return PowerUnitParams().replace(**s)


__all__ = [
    "ARM_SETTINGS",
    "CONTROL_SETTINGS",
    "DRIVE_SETTINGS",
    "LOAD_SETTINGS",
    "POWER_UNIT_SETTINGS",
    "Setting",
    "arm_from_settings",
    "check_settings",
    "control_from_settings",
    "drive_from_settings",
    "load_params_from_settings",
    "power_unit_from_settings",
]
