"""Mechanics of the CASE 580 backhoe arm in cylinder space.

- :mod:`.kinematics`: DH frames (Table 2.1, eq. 2.3), stroke <-> joint maps (eqs. A.16-A.30),
  tool point and its Jacobian, valid stroke ranges.
- :mod:`.dynamics`: ``M(x)``, ``h(x, v)``, ``G(x)`` (eq. 2.35) and joint-space ``D, C, G``
  (eq. 2.27).
- :mod:`.friction`, :mod:`.endstops`: per-cylinder friction (eq. 7.39) and end stops.
- :mod:`.integration`: :func:`arm_rhs`, :func:`holding_forces` and the :class:`Arm` with its
  fixed-cost step.
"""
from .dynamics import (
    coriolis_matrix_cylinder,
    gravity_cylinder_forces,
    joint_space_dynamics,
    mass_matrix_cylinder,
    velocity_forces_cylinder,
)
from .integration import Arm, ArmModel, arm_model, arm_rhs, holding_forces
from .kinematics import (
    bucket_angle_trig,
    check_strokes,
    dh_transforms,
    lever_arms,
    stroke_jacobian,
    stroke_to_joint,
    tool_jacobian,
    tool_point,
)

__all__ = [
    "Arm", "ArmModel", "arm_model", "arm_rhs", "bucket_angle_trig", "check_strokes",
    "coriolis_matrix_cylinder", "dh_transforms", "gravity_cylinder_forces", "holding_forces",
    "joint_space_dynamics", "lever_arms", "mass_matrix_cylinder", "stroke_jacobian",
    "stroke_to_joint", "tool_jacobian", "tool_point", "velocity_forces_cylinder",
]
