"""Python side of the FMU binary ``pyfmi2.c``: load an FMU's private code bundle and its slave.

The binary compiles this file once per process and calls two functions:

- :func:`load` imports the FMU's private package from its ``resources`` folder (by file
  location, never through ``sys.path``) and returns the pythonfmu ``Fmi2Slave`` subclass;
- :func:`describe` turns a Python exception into the one-paragraph message the binary logs.

The private package has a name unique to the FMU's build (``backhoe_fmu_<digest>``), so any
number of FMUs - of this project, of other builds of it, or the host's own packages - can live
in one interpreter. Its ``__init__`` imports every module of the bundle at once: once loaded,
an FMU needs nothing from its (possibly temporary) extraction folder, and a second instance of
the same build, extracted elsewhere, reuses the modules already imported.

The build runs the same :func:`load` in a child process to write the modelDescription, so a
bundle that cannot be imported fails the build, not the first host that loads it.
"""

import importlib
import importlib.util
import os
import sys
import traceback


def load(resources, package, module, cls):
    """The slave class ``cls`` of ``module`` inside the private ``package`` of ``resources``."""
    if not hasattr(sys, "argv"):  # an interpreter embedded by the binary has no argv
        sys.argv = [""]
    if package not in sys.modules:
        init = os.path.join(resources, package, "__init__.py")
        if not os.path.isfile(init):
            raise ImportError(f"the FMU's code bundle {init} is missing")
        spec = importlib.util.spec_from_file_location(
            package, init, submodule_search_locations=[os.path.dirname(init)])
        pkg = importlib.util.module_from_spec(spec)
        sys.modules[package] = pkg
        try:
            spec.loader.exec_module(pkg)
        except BaseException as exc:
            for name in [n for n in sys.modules if n == package or n.startswith(package + ".")]:
                del sys.modules[name]
            if isinstance(exc, ImportError) and not (exc.name or "").startswith(package):
                raise ImportError(
                    f"{exc}. The FMU runs in the Python at {sys.executable} "
                    f"({sys.version.split()[0]}); install what it needs there: "
                    f"{sys.executable} -m pip install -r "
                    f"{os.path.join(resources, 'requirements.txt')}") from exc
            raise
    return getattr(importlib.import_module(module), cls)


def describe(etype, value, tb):
    """One message for the FMI logger: the exception and the last frames of its traceback."""
    lines = traceback.format_exception(etype, value, tb, limit=-3)
    return "".join(lines).strip()
