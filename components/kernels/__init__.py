"""The models' hot kernels, written once in Python and compiled from the same source.

Each module here is plain Python that runs as it is; beside it a ``.pxd`` file declares the
types of its records and functions (Cython's "augmenting" declarations: no logic, only types),
so that Cython compiles the very same ``.py`` into an extension module that runs the same
operations in C. :mod:`components.native` compiles them (at the FMU build, or on first use)
and chooses which a component runs; both give the same numbers to the last bit
(``tests/test_native.py``).

- :mod:`.hydraulics`: bulk modulus, orifice laws, the drive's sub-step loop and continuous
  form, the power unit's;
- :mod:`.mechanics`: the arm's kinematics, dynamics, friction, end stops, ROS2 step and
  continuous form;
- :mod:`.control`: the reference profile's quintics, the PLC's sample of the three control
  laws.

A kernel takes a typed record of constants (a class of the same module, made by the
component that owns the parameters) and plain floats, and checks nothing; the components'
public methods check their inputs once. The components keep their state in a record of the
kernel too (``DriveState``, ``PumpState``, ``ArmWork``, ``ControlState``), which the
components' methods and the FMUs' compiled steps (``DriveStepper``, ``PumpStepper``,
``ArmStepper``, ``ProfileStepper``, ``ControllerStepper``: the usual FMU step on the FMU
binary's value array, which checks the inputs' ranges before) advance alike. Passing a record
of another kind is an error that names it (the compiled kernels check the type of every
record).
"""


def state_field(name: str, doc: str, settable: bool = False) -> property:
    """A component's property that reads (and, ``settable``, writes) the field ``name`` of its
    kernel state record ``self._st`` (``DriveState``, ``PumpState``)."""
    def get(self):
        return getattr(self._st, name)

    def put(self, value):
        setattr(self._st, name, value)

    return property(get, put if settable else None, doc=doc)
