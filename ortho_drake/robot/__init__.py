"""The two machines' kinematics: the UR5 (forward, inverse) and the omega.3's delta."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # Closed-form kinematics and lumped dynamics of the omega.3 as a rotary delta (paper eq. 5)
    "delta_kinematics": (
        "inv3", "solve3", "legs", "forward", "kinematics", "bias_acceleration", "gravity_torque",
        "mass_matrix", "transpose_times", "times", "limit_force", "step", "DeltaMechanism",
    ),
    # Compiled forward kinematics of the UR5 + Mini40 + drill from the published DH table
    "ur5_fk": (
        "sensor_rotation", "tip_state", "tip_generalized_force", "tip_pose_jacobian",
    ),
    # The UR5's initial configuration
    "ur5_ik": (
        "UnreachablePlanError", "tip_rotation", "elbow_up", "solve_initial_configuration",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
