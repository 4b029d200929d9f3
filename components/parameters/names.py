"""Names used throughout the project, defined once.

The order of :data:`CYLINDERS` is the order of every list and array of per-cylinder values
(strokes, forces, commands, drives) in the components, the FMUs, the system and the results.
"""

#: The four cylinders of the arm, each with its valve-cylinder drive (boom, dipper, extender,
#: bucket: links 1-4 of Table 2.1).
CYLINDERS = ("boom", "dipper", "extender", "bucket")
#: The three experiments of Chapters 5 and 8, in the order of Table 8.1.
SCENARIO_NAMES = ("acceleration", "progressive", "abrupt")
#: The three control laws of Chapters 6-8, in the order of Table 8.1.
LAW_NAMES = ("p", "vff-pi-hp", "3smc")

__all__ = ["CYLINDERS", "LAW_NAMES", "SCENARIO_NAMES"]
