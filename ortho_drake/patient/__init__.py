"""The patient: CT volumes, the synthetic vertebra, the bone surface, registration, the plan and
its check, the task geometry."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The bone surface of a CT, at the cortex's half-maximum
    "bone_mesh": (
        "bone_surface", "smoothed_gradient", "outward_normals", "half_maximum",
    ),
    # CT volumes
    "ct": (
        "CtError", "CtVolume", "density", "load_ct", "write_nifti",
    ),
    # The task geometry
    "geometry": (
        "vertebra_pose", "plan_frame", "task_frame", "haptic_task_frame", "TaskGeometry",
        "task_geometry",
    ),
    # The patient a scenario describes
    "patient": (
        "PatientError", "patient_ct", "bone_layers", "cortical_split", "surface_V",
    ),
    # A synthetic lumbar vertebra as a CT volume, built by code so that nothing needs a download
    "phantom": (
        "pedicle_axis", "bone_mask", "lumbar_phantom", "default_plan",
    ),
    # The plan's frame
    "plan": (
        "plan_rotation",
    ),
    # Checking a planned pilot hole against the CT
    "plan_check": (
        "PlanError", "PlanReport", "check_plan",
    ),
    # Paired-point rigid registration of the vertebra (CT) frame V to the robot base W
    "registration": (
        "RegistrationError", "Registration", "register_fiducials",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
