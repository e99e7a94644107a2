"""ortho-drake: attention-aware shared control for robot-assisted orthopedic drilling, on Drake.

The subpackages, lowest layer first; a module imports only from its own layer or lower ones
(tests/test_imports.py checks it, and that no imports go round in a cycle).
"""

LAYERS = (
    "framework",  # what the systems are built with: the 1 ms grid, shared handles, noise
    "config",     # the scenario schema, the tool, the shipped files
    "models",     # the UR5 + drill model
    "robot",      # UR5 forward and inverse kinematics, the omega.3's delta
    "patient",    # CT, phantom, bone surface, registration, plan and its check, task geometry
    "gaze",       # the headset sample, fixations and their filters, eye models, the scene
    "hardware",   # drivers, LCM types, the UR5 link, F/T calibration
    "systems",    # the LeafSystems: station, controller, participant
    "visual",     # Meshcat: the scene and the browser's controls
    "analysis",   # metrics, statistics, figures
    "builders",   # the Diagrams, the preflight, simulating
    "study",      # many trials: study, sweep, fault campaign, workers, results
    "cli",        # the command line
    "fixation_evaluation",  # python -m ortho_drake.fixation_evaluation: gaze's, by a short name
)
