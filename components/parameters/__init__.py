"""All thesis parameters in one place, each with its unit and source.

- :mod:`components.parameters.hydraulics`: fluid, power unit, valves, cylinders, drives
  (Tables 3.1-3.5, A.1, Appendix B).
- :mod:`components.parameters.mechanics`: arm geometry, masses, friction (Table 2.1,
  Appendix A, Tables C.4-C.7).
- :mod:`components.parameters.control`: controller gains and trajectory timing (Chapters 5-8).
- :mod:`components.parameters.names`: the names of the cylinders, scenarios and control laws.

Parameter sets are frozen dataclasses: copy one with ``.replace(field=value)`` and it is
validated again; a bad field raises :class:`components.errors.ParameterError` naming it.
"""
from ._validate import Checked, param

__all__ = ["Checked", "param"]
