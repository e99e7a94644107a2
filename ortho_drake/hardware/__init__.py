"""The real devices: drivers behind the station's ports, their LCM types, the UR5 link, the
emulator's drake-ur-driver, F/T calibration."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # The clock a driver stamps its messages with and ages its streams by
    "clock": (
        "WallClock", "SimulatedClock", "utime",
    ),
    # F/T calibration
    "ft_calibration": (
        "Calibration", "fit", "NetFtReader", "calibrate",
    ),
    # The headset's gaze over LCM
    "gaze_lcm": (
        "gaze_message", "decode_gaze", "GazeLcmReceiver",
    ),
    # The HoloLens 2's own eye tracker through hl2ss: its extended eye tracking stream
    "hl2ss_eet": (
        "unix_seconds", "eet_packet", "decode_packet", "room_from_headset_world", "Hl2ssEetLink",
        "Hl2ssGazeReceiver",
    ),
    # The AR overlay on the HoloLens 2 through hl2ss's Remote Unity Scene
    "hl2ss_rus": (
        "RusError", "command", "create_primitive", "set_active", "set_world_transform",
        "set_color", "set_text", "remove", "display_list", "unity_pose", "cylinder_pose",
        "text_rotation", "read_out", "OverlayScene", "RusLink", "overlay_period", "ArOverlay",
        "overlay_scene",
    ),
    # Registering the headset's world A to the room R through the haptic handle
    "headset_registration": (
        "check_point_count", "register_headset", "scenario_lines", "load_handle_positions",
    ),
    # The HoloLens 2's hands through hl2ss's spatial input stream
    "hl2ss_si": (
        "HandNotTrackedError", "SiFrame", "si_packet", "decode_si", "read_fingertip",
    ),
    # A stand-in for the HoloLens 2 running hl2ss
    "hl2ss_emulator": (
        "recording_source", "Hl2ssHeadsetEmulator",
    ),
    # A TCP client thread that keeps a session with a device going
    "reconnecting_client": (
        "ReconnectingClient", "receive",
    ),
    # The Mini40 through an ATI Net F/T box, over its RDT (Raw Data Transfer) UDP protocol
    "netft_rdt": (
        "describe_status", "request", "counts_per_unit", "parse_record", "NetFtReceiver",
        "NetFtServer",
    ),
    # The omega.3 in process through the Force Dimension SDK, behind a small device interface
    "omega_sdk": (
        "HardwareUnavailableError", "HapticDevice", "load_sdk", "ForceDimensionDevice",
        "SimulatedDeltaDevice", "read_handle", "OmegaDriver",
    ),
    # The operator's console over LCM
    "operator_lcm": (
        "OperatorReceiver", "send_reset",
    ),
    # An LCM message kept as its bytes, for subscribers that must survive bad messages
    "raw_lcm": (
        "LcmUnavailableError", "check_lcm", "RawLcmMessage", "add_raw_receiver",
    ),
    # drake-ur-driver and the UR5 behind it, for the emulator
    "ur5_emulator": (
        "DrakeUrDriverEmulator", "emulated_arm", "emulator_clock", "add_ur5_lcm_emulator",
    ),
    # The UR5 over LCM, wire-compatible with drake-ur-driver (the station's ``ur5`` device with
    # ``hardware.ur5: !LcmUr5Driver``
    "ur5_lcm": (
        "follows", "Ur5StatusReceiver", "Ur5CommandSender", "add_ur5_lcm_driver",
    ),
    # The UR5 through drake-ur-driver outside a trial: the start-up check, homing and the moves of
    # the F/T calibration
    "ur5_link": (
        "HardwareError", "Ur5Link", "clock_offset", "check_clock", "check_home", "probe",
        "startup_check",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
