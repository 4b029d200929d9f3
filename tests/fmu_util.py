"""Helpers to drive built FMUs through fmpy's low-level FMI 2 API in tests."""

from __future__ import annotations

import shutil
import weakref

from fmpy import extract, read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi2 import calloc as _calloc
from fmpy.fmi2 import free as _free


class Fmu:
    """One FMU instance with name-based get/set and captured log messages. Unless it is given
    the folder the FMU is unpacked in, it unpacks the FMU itself and removes that folder when it
    is closed (or, never closed, when it is collected)."""

    def __init__(self, path, instance_name: str, unzip_dir=None):
        self.md = read_model_description(str(path))
        self.dir = unzip_dir or extract(str(path))
        self._remove = (weakref.finalize(self, shutil.rmtree, self.dir, True)
                        if unzip_dir is None else None)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.messages: list[tuple[int, str]] = []

        def log(_env, _name, status, _category, message):
            self.messages.append((status, message.decode(errors="replace")))

        self._logger = fmi2CallbackLoggerTYPE(log)
        cb = fmi2CallbackFunctions()
        cb.logger = self._logger
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(_free)
        self._cb = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(loggingOn=True, callbacks=cb)

    def set(self, **values) -> None:
        for name, value in values.items():
            if self.types[name] == "String":
                self.fmu.setString([self.vr[name]], [value])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names):
        out = self.fmu.getReal([self.vr[n] for n in names])
        return out[0] if len(names) == 1 else out

    def init(self, t0: float = 0.0, **values) -> None:
        self.fmu.setupExperiment(startTime=t0)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()

    def step(self, t: float, h: float) -> None:
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)

    def close(self, terminate: bool = True) -> None:
        try:
            if terminate:
                self.fmu.terminate()
        finally:
            try:
                self.fmu.freeInstance()
            finally:
                if self._remove is not None:
                    self._remove()


