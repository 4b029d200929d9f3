"""The FMU types of the backhoe system: thin pythonfmu slaves over ``components/``.

:data:`FMU_TYPES` maps each model identifier to its wrapper module here (the slave class has the
model identifier as its name); :mod:`fmus.packaging` turns a wrapper into an ``.fmu``.
"""

#: model identifier -> wrapper module of ``fmus/`` (unique module names, one slave class each)
FMU_TYPES: dict[str, str] = {
    "HydraulicPowerUnit": "backhoe_hydraulic_power_unit",
    "ValveCylinder": "backhoe_valve_cylinder",
    "BackhoeMechanics": "backhoe_mechanics",
    "Payload": "backhoe_payload",
    "Trajectory": "backhoe_trajectory",
    "Controller": "backhoe_controller",
}
