"""The controller's LeafSystems: the paper's control laws, attention and the safety supervisor."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The affine map from the haptic handle to the drill target (paper eq. 3)
    "affine_map": (
        "pose_vector", "HapticToRobotMap",
    ),
    # FixationSegmenter and AttentionEstimator
    "attention": (
        "FixationSegmenter", "AttentionEstimator",
    ),
    # The bone's force on the drill in the robot task frame, from the F/T sensor's reading
    "ft_to_task_force": (
        "TaskForceLaw", "FtToTaskForce",
    ),
    # The gaze ray caster
    "gaze_ray_caster": (
        "GazeRayCaster",
    ),
    # The drill's depth along the plan as the controller measures it
    "measured_depth": (
        "MeasuredDepth",
    ),
    # The safety supervisor
    "safety": (
        "limit_joint_command", "supervisor_parameters", "SupervisorLaw", "gates",
        "SafetySupervisor",
    ),
    # The shared interaction controller on the haptic device (paper eqs
    "shared_impedance": (
        "shared_impedance_force", "feedback_filter_gain", "SharedImpedanceController",
    ),
    # The UR5 Cartesian servo (paper eq. 4, extended to position and orientation)
    "ur5_servo": (
        "rotation_error", "damped_pseudoinverse", "Ur5CartesianServo",
    ),
    # AllocationWeight
    "weight": (
        "AllocationWeight",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
