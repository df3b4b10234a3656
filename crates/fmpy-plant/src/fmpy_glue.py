"""Glue between heatflex's FMU plant and FMPy: open an FMI 2.0 co-simulation FMU, step it,
and keep the FMU's log messages so that errors can quote them."""

import itertools
import shutil
import tempfile

from fmpy import extract, read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2True,
    fmi2ValueReference,
)

STATUS = ["OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING"]

# One callback structure for all instances; messages are routed to their session by instance
# name. FMPy's native logger proxy (which formats printf arguments) is not used: it keeps a single
# Python logger for the whole process, which the next FMPy call (simulate_fmu, for instance)
# replaces. Messages therefore arrive as the FMU's format string, with `%%` for `%`.
_MESSAGES = {}
_COUNTER = itertools.count(1)


def _route_log(component, instance, status, category, message):
    label = STATUS[status] if 0 <= status < len(STATUS) else str(status)
    name = instance.decode("utf-8", "replace") if instance else ""
    log = _MESSAGES.get(name)
    if log is not None:
        text = message.decode("utf-8", "replace").replace("%%", "%")
        log.append(f"[{label}] {text}")
        del log[:-20]


_CALLBACKS = fmi2CallbackFunctions()
_CALLBACKS.logger = fmi2CallbackLoggerTYPE(_route_log)
_CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
_CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


def describe(path):
    """The model description as plain data: fmi version, co-simulation identifier, guid and
    variables (name -> (value reference, type, causality, unit))."""
    md = read_model_description(path)
    variables = {}
    for v in md.modelVariables:
        unit = v.unit
        if unit is None and v.declaredType is not None:
            unit = getattr(v.declaredType, "unit", None)
        variables[v.name] = (v.valueReference, v.type, v.causality, unit or "")
    cs = md.coSimulation.modelIdentifier if md.coSimulation is not None else None
    return md.fmiVersion, cs, md.guid, variables


class Session:
    def __init__(self, path, start_time, real_starts, integer_starts):
        self.name = f"heatflex-{next(_COUNTER)}"
        self.messages = _MESSAGES.setdefault(self.name, [])
        fmi_version, identifier, guid, _ = describe(path)
        self.unzipdir = tempfile.mkdtemp(prefix="heatflex-fmu-")
        try:
            extract(path, unzipdir=self.unzipdir)
            self.slave = FMU2Slave(
                guid=guid,
                unzipDirectory=self.unzipdir,
                modelIdentifier=identifier,
                instanceName=self.name,
            )
            self.slave.instantiate(callbacks=_CALLBACKS, loggingOn=False)
            self.slave.setupExperiment(startTime=start_time)
            if real_starts:
                self.slave.setReal(list(real_starts.keys()), list(real_starts.values()))
            if integer_starts:
                self.slave.setInteger(list(integer_starts.keys()), list(integer_starts.values()))
            self.slave.enterInitializationMode()
            self.slave.exitInitializationMode()
        except BaseException:
            shutil.rmtree(self.unzipdir, ignore_errors=True)
            _MESSAGES.pop(self.name, None)
            raise

    def last_messages(self):
        return " | ".join(self.messages[-3:])

    def get(self, output_vrs):
        return self.slave.getReal(output_vrs)

    def bind(self, input_vrs, output_vrs):
        """Fixed ctypes arrays for step(): the caller writes the inputs into the first and reads
        the outputs from the second through the buffer protocol, so that a step creates no
        Python lists or arrays."""
        self._input_vrs = (fmi2ValueReference * len(input_vrs))(*input_vrs)
        self._inputs = (fmi2Real * len(input_vrs))()
        self._output_vrs = (fmi2ValueReference * len(output_vrs))(*output_vrs)
        self._outputs = (fmi2Real * len(output_vrs))()
        # As native-format memoryviews: ctypes' own buffers leave out the strides that the reader
        # asks for, and name the format with an explicit byte order ('<d').
        return (
            memoryview(self._inputs).cast("B").cast("d"),
            memoryview(self._outputs).cast("B").cast("d"),
        )

    def step(self, time, dt):
        """One communication step through FMPy's bound FMI functions (the calls of FMU2Slave's
        setReal, doStep and getReal, on the arrays of bind())."""
        s = self.slave
        s.fmi2SetReal(s.component, self._input_vrs, len(self._input_vrs), self._inputs)
        s.fmi2DoStep(s.component, time, dt, fmi2True)
        s.fmi2GetReal(s.component, self._output_vrs, len(self._output_vrs), self._outputs)

    def close(self):
        try:
            self.slave.terminate()
            self.slave.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self.unzipdir, ignore_errors=True)
        _MESSAGES.pop(self.name, None)
