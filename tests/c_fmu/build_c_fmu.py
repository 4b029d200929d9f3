"""Compile the hand-written C FMUs of the tests against fmpy's FMI 2 headers.

- ``ChainPayloadC.fmu`` (``chain_payload.c``): the chain load with the Payload interface, for
  the swap tests, and its faulty variants (crash, hang, error for one kind of load from a
  given time) for the reliability tests;
- ``LinearElement.fmu`` (``linear_element.c``): a first-order element of known behaviour for
  the master tests, with start values of its parameters chosen per build (so a crashing,
  hanging or failing variant is just another build).
"""

import subprocess
import uuid
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).parent


def _compile(source: Path, so: Path) -> Path:
    headers = Path(fmpy.__file__).parent / "c-code"
    so.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["cc", "-shared", "-fPIC", "-O2", "-std=c11", "-Wall", "-Wextra", "-Werror",
                    "-I", str(headers), str(source), "-o", str(so), "-lm"], check=True)
    return so


def build(out_dir: Path, fault: str | None = None, name: str = "ChainPayloadC") -> Path:
    """``<name>.fmu`` (ChainPayloadC) in ``out_dir``; ``fault`` ("KIND ACTION TIME", e.g.
    "pallet crash 0.3") makes the faulty variant of chain_payload.c."""
    out_dir = Path(out_dir)
    so = out_dir / "ChainPayloadC.so"
    if not so.exists():
        _compile(HERE / "chain_payload.c", so)
    fmu = out_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(HERE / "modelDescription.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/ChainPayloadC.so")
        if fault is not None:
            z.writestr("resources/fault.txt", fault + "\n")
    return fmu


#: (name, causality, default start) in value-reference order, see linear_element.c
LINEAR_VARIABLES = (
    ("u", "input", 0.0), ("y", "output", None), ("x", "output", None),
    ("a", "parameter", 0.0), ("b", "parameter", 0.0), ("c", "parameter", 1.0),
    ("d", "parameter", 0.0), ("x0", "parameter", 0.0), ("offset", "parameter", 0.0),
    ("fail_time", "parameter", -1.0), ("crash_time", "parameter", -1.0),
    ("hang_time", "parameter", -1.0),
)


def build_linear(out_dir: Path, name: str = "LinearElement", **starts: float) -> Path:
    """``<name>.fmu`` (model identifier LinearElement) with the given parameter start values."""
    out_dir = Path(out_dir)
    so = out_dir / "LinearElement.so"
    if not so.exists():
        _compile(HERE / "linear_element.c", so)
    unknown = set(starts) - {v[0] for v in LINEAR_VARIABLES}
    if unknown:
        raise ValueError(f"LinearElement has no parameter {sorted(unknown)}")
    rows, values = [], []
    for vr, (var, causality, start) in enumerate(LINEAR_VARIABLES):
        start = starts.get(var, start)
        if start is not None:
            values.append(f"{vr} {start!r}\n")
        attrs = f'name="{var}" valueReference="{vr}" causality="{causality}"'
        if causality == "parameter":
            attrs += ' variability="fixed"'
        if causality == "output":
            attrs += ' initial="calculated"'
        real = "<Real/>" if start is None else f'<Real start="{start!r}"/>'
        rows.append(f'    <ScalarVariable {attrs} description="{var}">{real}</ScalarVariable>')
    md = f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="LinearElement" guid="{{{uuid.uuid4()}}}"
  description="x' = a x + b u, y = c x + d u + offset (test element)"
  generationTool="hand-written" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="LinearElement" canHandleVariableCommunicationStepSize="true"/>
  <DefaultExperiment startTime="0" stepSize="0.001"/>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="2" dependencies="1"/><Unknown index="3" dependencies=""/></Outputs>
    <InitialUnknowns>
      <Unknown index="2" dependencies="1"/><Unknown index="3" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"""
    fmu = out_dir / f"{name}.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", md)
        z.writestr("resources/starts.txt", "".join(values))
        z.write(so, "binaries/linux64/LinearElement.so")
    return fmu


if __name__ == "__main__":
    print(build(HERE / "out"), build_linear(HERE / "out"))
