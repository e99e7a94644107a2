"""The Diagrams: station, controller and participant joined in a trial; the haptic demo, the
gaze-only pipeline, the emulator; simulating them."""

from ortho_drake.framework.exports import lazy_exports

# Each module, what it holds and its public names (each imported on first use).
EXPORTS = {
    # From gaze samples to the allocation weight
    "attention_pipeline": (
        "AttentionPipeline", "run_gaze_only",
    ),
    # The controller
    "controller": (
        "Controller", "make_controller",
    ),
    # The driver emulator
    "emulator": (
        "build_emulator",
    ),
    # The example gaze recording the package ships (``ortho_drake/data/example_gaze.csv``)
    "example_gaze": (
        "example_samples", "write_example",
    ),
    # Fault injection at the station's ports
    "faults": (
        "entry_cortex", "world_scenario", "faulted_ports", "PortFault", "add_faults",
    ),
    # The haptic side on its own
    "haptic_demo": (
        "StandInThrust", "DemoRun", "build_haptic_demo", "summarize", "simulate_demo",
        "run_haptic_demo",
    ),
    # Logging output ports with Drake's VectorLogSink, reading the logs back as arrays, and writing
    # them to a .npz file (the one writer every command uses)
    "logs": (
        "Loggers", "add_loggers", "read_logs", "write_npz",
    ),
    # The simulated participant
    "participant": (
        "make_participant",
    ),
    # The checks of a scenario against the world it names, before anything is built or run
    "preflight_checks": (
        "preflight",
    ),
    # Simulating a built Diagram the way every run of the project does
    "simulation": (
        "simulate",
    ),
    # The station
    "station": (
        "Station", "Ur5Hardware", "add_ur5_plant", "add_ur5_hardware", "StationParts",
        "make_station", "SimulatedWorld", "add_simulated_world",
    ),
    # One drilling trial: the participant, the station and the controller, connected by port name
    "trial": (
        "Trial", "connect_by_name", "log_name", "reset_pulse", "build_trial", "simulate_trial",
        "warm_up", "run_trial",
    ),
    # The one place that decides where the allocation weight w comes from
    "w_source": (
        "uses_attention", "piecewise_constant", "w_schedule", "WSource", "add_w_source",
    ),
}
__all__ = sorted(name for names in EXPORTS.values() for name in names)
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
