"""The station's LeafSystems: the devices and the world, simulated."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The drill-bone interaction along the planned path
    "drill_bone": (
        "thrust_steady", "feed_for_thrust", "layer_tops", "DrillBoneLaw",
        "DrillBoneForce",
    ),
    # The simulated HoloLens 2 eye tracker
    "eye_tracker": (
        "TrackerError", "EyeTracker",
    ),
    # The ATI Mini40 F/T sensor, simulated
    "ft_sensor": (
        "FtTransducer", "FtSensor",
    ),
    # Recorded gaze
    "gaze_replay": (
        "GazeCsvError", "load_gaze_csv", "coverage_warning", "coverage_error", "write_gaze_csv",
        "GazeReplaySource",
    ),
    # The simulated Force Dimension omega.3 (paper eq. 5)
    "haptic_plant": (
        "DeltaDynamics", "HapticPlant",
    ),
    # The UR5's joint-level tracking controller, discrete, from Drake's C++ building blocks
    "ur5_joint_controller": (
        "JointController",
    ),
    # The speedj reference of the simulated UR5's control box (the station's ``ur5`` device)
    "ur5_speedj": (
        "speedj_update", "SpeedjIntegrator",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
