"""The FMU types of the backhoe system: thin pythonfmu slaves over ``components/``.

:data:`FMU_TYPES` maps each model identifier to its wrapper module here (the slave class has the
model identifier as its name); :mod:`fmus.packaging` turns a wrapper into an ``.fmu``.

Each drive is an FMU type of its own (:data:`DRIVE_TYPES`), built from the one valve-cylinder
wrapper with its thesis parameter set fixed: the drive is part of the FMU, not a parameter that
a host could drop. Every FMU's start values are those of the system's default experiment
(:mod:`components.experiments`), so a host that applies no parameters runs that experiment.
"""

from components.parameters.names import CYLINDERS

#: cylinder -> model identifier of its drive FMU (``BoomDrive``, ``DipperDrive``, ...)
DRIVE_TYPES: dict[str, str] = {d: f"{d.capitalize()}Drive" for d in CYLINDERS}

#: model identifier -> wrapper module of ``fmus/`` (one slave class per model identifier)
FMU_TYPES: dict[str, str] = {
    "HydraulicPowerUnit": "backhoe_hydraulic_power_unit",
    **{t: "backhoe_valve_cylinder" for t in DRIVE_TYPES.values()},
    "BackhoeMechanics": "backhoe_mechanics",
    "Payload": "backhoe_payload",
    "Trajectory": "backhoe_trajectory",
    "Controller": "backhoe_controller",
}
