"""LCM message types of the hardware ports: the ``.lcm`` definitions here and the Python that
``lcm-gen -p`` (the PyPI ``lcm`` package) generated from them, in one package per LCM package
(``drake_ur_driver``: wire-compatible with drake-ur-driver; ``ortho_drake_lcm``: this
project's own, the headset's gaze). Regenerate with

    lcm-gen -p --ppath ortho_drake/lcmtypes ortho_drake/lcmtypes/*.lcm

(tests/test_drivers.py checks the shipped Python is that output).
"""
