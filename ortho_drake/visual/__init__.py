"""What a person sees: the scene in Meshcat, the browser's controls, the AR vertebra for the
headset."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The AR vertebra for the headset's Unity app
    "ar_scene_export": (
        "export_ar_scene",
    ),
    # Meshcat controls that let the person at the browser act as the surgeon
    "meshcat_controls": (
        "MeshcatPush", "MeshcatDistraction", "MeshcatSetting", "MeshcatReset",
    ),
    # The scene in Drake's Meshcat
    "visualization": (
        "camera_view", "SceneOverlay", "add_meshcat",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
