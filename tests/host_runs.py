"""One run of the built system in one co-simulation host, the way the host's own documentation
says to run it; used by ``tests/test_hosts.py`` in a process of its own per run.

    python tests/host_runs.py HOST BUILD_FOLDER VARIANT STOP_TIME OUT.npz
    python tests/host_runs.py --table BUILD_FOLDER       # every run in every host: the docs' table

``HOST`` is ``ours`` (this project's master, Jacobi coupling), ``libcosim`` (libcosimpy),
``ecos`` (Ecos's ``ecos simulate`` program, from ecospy) or ``container`` (the FMU container of
fmu-manipulation-toolbox, simulated with fmpy). ``VARIANT`` is a run of Table 8.1
(``abrupt_p``) or ``default``: the system as ``BackhoeSystem.ssp`` is, with no option that
names a variant. ``OUT.npz`` gets the dipper stroke ``x`` and the reference ``x_ref`` at every
step, and ``argv``: the host's command line or call. The process exits with status 0 only when
the host ran to the end and terminated cleanly.
"""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

NS = 1_000_000  # libcosim's step in ns: 1 ms


def ecos_program(workdir: Path) -> tuple[Path, dict[str, str]]:
    """Ecos's ``ecos`` program (ecospy ships it in ``ecospy/binaries/`` without its run bit:
    copied here with it, beside its ``proxyfmu``) and the environment it runs in (``libtbb.so.12``
    of the ``tbb`` package on ``LD_LIBRARY_PATH``)."""
    from importlib.metadata import files
    from importlib.util import find_spec

    spec = find_spec("ecospy")
    if spec is None or spec.origin is None:
        raise RuntimeError("ecospy is not installed")
    shipped = Path(spec.origin).parent / "binaries"
    bindir = workdir / "ecos-bin"
    bindir.mkdir(exist_ok=True)
    for name in ("ecos", "proxyfmu"):
        target = bindir / name
        shutil.copy2(shipped / name, target)
        target.chmod(target.stat().st_mode | stat.S_IXUSR)
    tbb = [f.locate() for f in (files("tbb") or []) if f.name == "libtbb.so.12"]
    if not tbb:
        raise RuntimeError("the tbb package (libtbb.so.12) is not installed")
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        [str(Path(tbb[0]).resolve().parent)] + [p for p in [env.get("LD_LIBRARY_PATH")] if p])
    return bindir / "ecos", env


#: Ecos's CSV configuration (its schema ``resources/schema/CsvConfig.xsd``): the two signals
#: compared, every step. Without one Ecos writes every variable of the system at every step,
#: which took 14 of the 20 s of a 12 s run here.
ECOS_CSV_CONFIG = """<?xml version="1.0" encoding="utf-8"?>
<ecos:CsvConfig xmlns:ecos="http://github.com/Ecos-platform/libecos/resources/schema/CsvConfig"
                decimationFactor="1">
  <ecos:components>
    <ecos:component name="arm"><ecos:variable name="x_dipper"/></ecos:component>
    <ecos:component name="traj"><ecos:variable name="x_ref"/></ecos:component>
  </ecos:components>
</ecos:CsvConfig>
"""


def run_ecos(build: Path, variant: str, stop: float, workdir: Path):
    exe, env = ecos_program(workdir)
    config = workdir / "csv-config.xml"
    config.write_text(ECOS_CSV_CONFIG)
    argv = [str(exe), "simulate", "--path", str(build / "BackhoeSystem.ssp"), "--stepSize",
            "0.001", "--stopTime", repr(stop), "--csvConfig", str(config)]
    if variant != "default":
        argv += ["--parameterSet", variant]
    proc = subprocess.run(argv, cwd=workdir, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"ecos exited with status {proc.returncode}:\n{proc.stdout[-3000:]}"
                           f"\n{proc.stderr[-3000:]}")
    import csv

    with open(workdir / "BackhoeSystem.csv", newline="") as f:
        rows = csv.reader(f)
        head = [h.strip() for h in next(rows)]
        ix, ir = head.index("arm::x_dipper[REAL]"), head.index("traj::x_ref[REAL]")
        data = np.array([(float(r[ix]), float(r[ir])) for r in rows])
    return data[:, 0], data[:, 1], argv


def run_libcosim(build: Path, variant: str, stop: float, workdir: Path):
    from fmpy import read_model_description
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.WARNING)
    folder = build / "BackhoeSystem"
    path = build / "BackhoeSystem.ssp" if variant == "default" else folder / f"{variant}.ssd"
    ex = CosimExecution.from_ssp_file(ssp_path=str(path), step_size=NS)
    idx = {s.name.decode(): s.index for s in ex.slave_infos()}

    def vr(fmu, name):
        md = read_model_description(str(folder / "resources" / fmu))
        return next(v.valueReference for v in md.modelVariables if v.name == name)

    arm, ref = vr("BackhoeMechanics.fmu", "x_dipper"), vr("Trajectory.fmu", "x_ref")
    n = int(round(stop * 1000))
    obs = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(obs)
    obs.start_time_series(idx["arm"], arm, CosimVariableType.REAL)
    obs.start_time_series(idx["traj"], ref, CosimVariableType.REAL)
    if not ex.simulate_until(target_time=n * NS):
        raise RuntimeError("libcosim stopped the simulation")
    x, r, step = [], [], 0
    while step <= n:
        _, sa, a = obs.time_series_real_samples(idx["arm"], arm, step, 2000)
        _, sb, b = obs.time_series_real_samples(idx["traj"], ref, step, 2000)
        if sa != sb or not sa or sa[0] != step:
            raise RuntimeError(f"libcosim's time series disagree at step {step}")
        x += a
        r += b
        step = sa[-1] + 1
    return np.array(x), np.array(r), [f"CosimExecution.from_ssp_file({str(path)!r}, {NS})"]


def run_container(build: Path, variant: str, stop: float, workdir: Path):
    import fmpy

    if variant == "default":
        src = workdir / "BackhoeSystem.ssp"
        shutil.copy2(build / "BackhoeSystem.ssp", src)
        argv = ["fmucontainer", "-container", f"{src.name}:0.001", "-fmu-directory",
                str(workdir)]
        fmu, names = workdir / "BackhoeSystem.fmu", ("backhoemechanics.x_dipper",
                                                      "trajectory.x_ref")
    else:
        from cosim.core.fmucontainer import container_name

        folder = workdir / "BackhoeSystem"
        shutil.copytree(build / "BackhoeSystem", folder)
        argv = ["fmucontainer", "-container", f"{variant}.json", "-fmu-directory", str(folder)]
        fmu, names = folder / container_name(variant), ("arm.x_dipper", "traj.x_ref")
    exe = shutil.which("fmucontainer", path=str(Path(sys.executable).parent))
    proc = subprocess.run([exe or "fmucontainer", *argv[1:]], capture_output=True, text=True)
    if proc.returncode != 0 or not fmu.exists():
        raise RuntimeError(f"fmucontainer failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n"
                           f"{proc.stderr[-3000:]}")
    # fmpy raises if any call fails, fmi2Terminate included
    res = fmpy.simulate_fmu(str(fmu), stop_time=stop, step_size=0.001, output_interval=0.001,
                            output=list(names))
    return res[names[0]], res[names[1]], argv + [
        f"fmpy.simulate_fmu({fmu.name!r}, stop_time={stop}, step_size=0.001, "
        f"output_interval=0.001, output={list(names)})"]


def run_ours(build: Path, variant: str, stop: float, workdir: Path):
    from cosim.core.engine import run_cosim
    from cosim.core.system import DEFAULT_RUN

    scenario, controller = DEFAULT_RUN if variant == "default" else variant.split("_", 1)
    res = run_cosim(scenario, controller, duration=stop, ssp=build / "BackhoeSystem.ssp",
                    coupling="jacobi")
    if res.error:
        raise RuntimeError(res.error)
    return (np.asarray(res.x_dipper), np.asarray(res.data["x_ref"]),
            [f"run_cosim({scenario!r}, {controller!r}, coupling='jacobi')"])


HOSTS = {"ours": run_ours, "libcosim": run_libcosim, "ecos": run_ecos,
         "container": run_container}


def table(build: str) -> str:
    """Every run of Table 8.1 and the default system in every host, two runs at a time (each in
    a process of its own): the Markdown table of ``docs/fmus-in-other-tools.md``."""
    from concurrent.futures import ThreadPoolExecutor

    from components.experiments import get_scenario
    from cosim.core.system import DEFAULT_RUN, runs, variant_name

    variants = ["default"] + [variant_name(*r) for r in runs()]
    laws = {"p": "P", "vff-pi-hp": "VFF-PI-HP", "3smc": "3SMC"}
    tmp = Path(tempfile.mkdtemp(prefix="host_table_"))

    def stop(v):
        return get_scenario(DEFAULT_RUN[0] if v == "default" else v.split("_", 1)[0]).duration

    def run(job):
        v, h = job
        out = tmp / f"{v}-{h}.npz"
        p = subprocess.run([sys.executable, __file__, h, build, v, repr(stop(v)), str(out)],
                           capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"{h} on {v} failed:\n{p.stderr[-2000:]}")
        return job, np.load(out)

    with ThreadPoolExecutor(2) as pool:
        got = dict(pool.map(run, [(v, h) for v in variants for h in HOSTS]))
    rows = ["| run | ours, Jacobi: RMS [mm] | libcosim | Ecos | FMU container |",
            "|---|---|---|---|---|"]
    for v in variants:
        ours = got[(v, "ours")]
        cells = []
        for h in ("libcosim", "ecos", "container"):
            d = got[(v, h)]
            n = len(d["x"])
            gap = float(np.max(np.abs(d["x"] - ours["x"][:n])))
            rms = float(np.sqrt(np.mean(np.square(d["x"] - d["x_ref"]))))
            ref = float(np.sqrt(np.mean(np.square((ours["x"] - ours["x_ref"])[:n]))))
            cells.append("identical" if gap == 0.0 else "same to its 6 decimals"
                         if h == "ecos" and gap <= 0.5e-6 + 1e-15 else
                         f"{100 * (rms / ref - 1):+.2f} %")
        scenario, law = (DEFAULT_RUN if v == "default" else v.split("_", 1))
        name = "default: `BackhoeSystem.ssp` as it is" if v == "default" else \
            f"{scenario} / {laws[law]}"
        rms = float(np.sqrt(np.mean(np.square(ours["x"] - ours["x_ref"])))) * 1e3
        rows.append(f"| {name} | {rms:.6g} | " + " | ".join(cells) + " |")
    shutil.rmtree(tmp, ignore_errors=True)
    return "\n".join(rows) + "\n"


def main(argv: list[str]) -> int:
    if argv and argv[0] == "--table":
        print(table(argv[1]), end="")
        return 0
    host, build, variant, stop, out = argv
    with tempfile.TemporaryDirectory(prefix=f"host_{host}_") as tmp:
        x, x_ref, call = HOSTS[host](Path(build), variant, float(stop), Path(tmp))
    np.savez(out, x=np.asarray(x, float), x_ref=np.asarray(x_ref, float), argv=np.array(call))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
