"""Descriptions of the system for Renault's FMU container (``fmu-manipulation-toolbox``).

``fmucontainer`` turns a system into one FMU that runs the others inside it. From an SSP file
it reads only ``SystemStructure.ssd`` and ignores its ``ssv:`` parameter values, so a container
of ``BackhoeSystem.ssp`` runs the FMUs' start values: the default experiment. Every run of
Table 8.1 is also written as the container's own JSON description, with the run's parameters as
start values: ``BackhoeSystem/<variant>.json`` beside ``<variant>.ssd``, the FMUs named by their
paths in ``resources/``, built with::

    fmucontainer -container abrupt_p.json -fmu-directory BackhoeSystem

into ``BackhoeSystem/abrupt_p.fmu``. The container exposes the outputs a run records
(:data:`cosim.core.system.RECORDED`) as ``instance.variable`` (``arm.x_dipper``, ``traj.x_ref``) and
steps its FMUs as the container does by default: all get their inputs, then all step (Jacobi),
at the system's step. ``docs/fmus-in-other-tools.md`` has the measured results.
"""

from __future__ import annotations

import json

from .ssp import ConnectionSpec, InstanceSpec


def container_name(variant: str) -> str:
    """File name of the container FMU of ``variant``: its model identifier must be a C name,
    so ``abrupt_vff-pi-hp`` becomes ``abrupt_vff_pi_hp.fmu``."""
    return variant.replace("-", "_") + ".fmu"


def container_json(variant: str, instances: list[InstanceSpec],
                   connections: list[ConnectionSpec], start: dict[str, dict],
                   outputs: dict[str, list[str]], step_size: float) -> bytes:
    """The JSON description of one variant (see the module docstring).

    ``start`` is ``{instance: {parameter: value}}``, ``outputs`` ``{instance: [names]}``; the
    FMUs are listed in the order of ``instances``, which the container also initialises them in
    (loops cut before their first FMU).
    """
    path = {i.name: f"resources/{i.fmu_type}.fmu" for i in instances}
    doc = {
        "name": container_name(variant),
        "step_size": step_size,
        "mt": False,
        "sequential": False,
        "auto_link": False,
        "auto_input": False,
        "auto_output": False,
        "auto_parameter": False,
        "auto_local": False,
        "fmu": [path[i.name] for i in instances],
        "link": [[path[c.start_element], c.start_connector, path[c.end_element], c.end_connector]
                 for c in connections],
        "start": [[path[inst], name, value] for inst, values in start.items()
                  for name, value in values.items()],
        "output": [[path[inst], name, f"{inst}.{name}"] for inst, names in outputs.items()
                   for name in names],
    }
    return (json.dumps(doc, indent=1) + "\n").encode()


__all__ = ["container_json", "container_name"]
