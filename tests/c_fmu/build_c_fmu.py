"""Compile tests/c_fmu/chain_payload.c against fmpy's FMI 2 headers into ChainPayloadC.fmu."""

import subprocess
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).parent


def build(out_dir: Path) -> Path:
    headers = Path(fmpy.__file__).parent / "c-code"
    out_dir.mkdir(parents=True, exist_ok=True)
    so = out_dir / "ChainPayloadC.so"
    subprocess.run(["gcc", "-shared", "-fPIC", "-O2", "-Wall", "-Werror", "-I", str(headers),
                    str(HERE / "chain_payload.c"), "-o", str(so), "-lm"], check=True)
    fmu = out_dir / "ChainPayloadC.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(HERE / "modelDescription.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/ChainPayloadC.so")
    return fmu


if __name__ == "__main__":
    print(build(HERE / "out"))
