"""Physics and control laws of the CASE 580 backhoe servo rig as plain Python.

No FMI, no files, no printing: the FMU wrappers in ``fmus/`` and the monolithic reference
simulation in ``cosim/`` call the same code. Parameters with their thesis sources live in
:mod:`components.parameters`.
"""
