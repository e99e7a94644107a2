"""The simulated participant's LeafSystems: hand, eyes, distraction."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The distraction phase of the protocol (paper Sec. IV.A)
    "distraction": (
        "DistractionSchedule",
    ),
    # The simulated participant's eyes as a Drake system (the participant's half of the gaze)
    "surgeon_gaze": (
        "SurgeonGaze",
    ),
    # The simulated participant's hand on the haptic handle
    "surgeon_hand": (
        "HandIntent", "grip_force_gain", "tremor_force", "SurgeonHand",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
