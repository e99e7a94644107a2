"""The UR5 + Mini40 + drill model: its URDF, generated from the published DH table, and the
kinematic plant parsed from it."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The UR5 (CB3) with an ATI Mini40 F/T sensor and a bone drill, as a URDF built from DH
    "ur5": (
        "Ur5Model", "ur5_model", "dh_transform", "dh_forward", "ur5_urdf_text", "add_ur5",
        "kinematic_ur5",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
