"""The port contract: every port that joins the station, the controller and the participant
of a trial, with its size, unit and frame, which side makes it and which reads it.

The trial connects these by name (``builders/trial.py``); the fault injector and the safety
supervisor take their sizes from here, ``docs/architecture.md``'s tables list the same ports
(tests/test_architecture.py checks both against this and against the built Diagrams). The
controller's status outputs, which only the logs and displays read, are here too, each named
for the stage that makes it (``safety.mode``).

Frames, and the suffix a port's name carries for its frame: ``_Th`` the haptic task frame T_h
(the handle's home, the axes of the device base H), ``_T`` the robot's task frame T (the entry
point, +z along the plan), ``_S`` the F/T sensor's frame, ``_W`` the world.
"""

from __future__ import annotations

from dataclasses import dataclass

GRID = 0.001  # s: every periodic event of the project is on it (docs/architecture.md, Timing)


@dataclass(frozen=True)
class Port:
    """One port of the contract: ``source`` makes it, ``sink`` reads it."""

    name: str
    size: int
    unit: str
    source: str
    sink: str
    only: str = ""  # when the port exists only in some trials: which


STATION, CONTROLLER, PARTICIPANT, LOGS = "station", "controller", "participant", "logs"

# Between the station's devices and the controller: what a hardware driver provides.
DEVICE_PORTS = (
    Port("omega.f_cmd_Th", 3, "N, T_h", CONTROLLER, STATION),
    Port("omega.x_Th", 3, "m, T_h", STATION, CONTROLLER),
    Port("omega.xdot_Th", 3, "m/s, T_h", STATION, CONTROLLER),
    Port("omega.theta", 3, "rad", STATION, CONTROLLER),
    Port("omega.force_saturated", 1, "0/1", STATION, CONTROLLER),
    Port("ur5.v_cmd", 6, "rad/s", CONTROLLER, STATION),
    Port("ur5.q_measured", 6, "rad", STATION, CONTROLLER),
    Port("ur5.v_measured", 6, "rad/s", STATION, CONTROLLER),
    Port("ft.wrench_S", 6, "N, N*m, S", STATION, CONTROLLER),
    Port("ft.saturated", 1, "0/1", STATION, CONTROLLER),
    Port("ur5.status", 5, "s, mode, counts, s", STATION, CONTROLLER),
    Port("ft.status", 6, "s, word, counts", STATION, CONTROLLER),
    Port("gaze.status", 5, "s, counts, 0/1", STATION, CONTROLLER),
    Port("operator.reset", 1, "pulse", STATION, CONTROLLER),
    Port("gaze.sample", 15, "s, m, quaternion w x y z", STATION, CONTROLLER),
)
# Simulation only: the participant's hand and eyes on the simulated station.
PARTICIPANT_PORTS = (
    Port("participant.f_hand_Th", 3, "N, T_h", PARTICIPANT, STATION),
    Port("participant.eye", 12, "eye state", PARTICIPANT, STATION),
)
# Simulation only: the simulated world's truth, for the participant (what the AR display shows)
# and the logs; a real station has none.
TRUTH_PORTS = (
    Port("truth.thrust", 1, "N", STATION, PARTICIPANT),
    Port("truth.depth", 1, "m", STATION, PARTICIPANT),
    Port("truth.front", 1, "m", STATION, PARTICIPANT),
    Port("truth.layer", 1, "index", STATION, PARTICIPANT),
    Port("truth.lateral_offset", 1, "m", STATION, PARTICIPANT),
    Port("truth.p_tip_T", 3, "m, T", STATION, PARTICIPANT),
)
# The controller's status, for the logs and displays.
STATUS_PORTS = (
    Port("impedance.f_add_Th", 3, "N, T_h", CONTROLLER, LOGS),
    Port("impedance.fault", 1, "0/1", CONTROLLER, LOGS),
    Port("servo.velocity_limited", 1, "0/1", CONTROLLER, LOGS),
    Port("servo.fault", 1, "0/1", CONTROLLER, LOGS),
    Port("map.p_WD_des", 3, "m, W", CONTROLLER, LOGS),
    Port("estimate.depth_measured", 1, "m", CONTROLLER, LOGS),
    Port("estimate.f_sensor_T", 3, "N, T", CONTROLLER, LOGS),
    Port("safety.w", 1, "0..1", CONTROLLER, LOGS),
    Port("safety.mode", 1, "index", CONTROLLER, LOGS),
    Port("safety.reasons", 14, "flags", CONTROLLER, LOGS),
    Port("safety.d_limit", 1, "m", CONTROLLER, LOGS),
    Port("attention.alpha", 1, "0..1", CONTROLLER, LOGS, "attention"),
    Port("attention.alpha_raw", 1, "0..1", CONTROLLER, LOGS, "attention"),
    Port("attention.gaze", 9, "s, 0/1, label, m, R; unit, R", CONTROLLER, LOGS, "attention"),
    Port("attention.classified", 4, "s, class, label, 0/1", CONTROLLER, LOGS, "attention"),
    Port("meshcat.setting", 1, "index", CONTROLLER, LOGS, "interactive"),
)
CONTRACT = {port.name: port for port in (*DEVICE_PORTS, *PARTICIPANT_PORTS, *TRUTH_PORTS,
                                         *STATUS_PORTS)}


def size(name: str) -> int:
    """The contract's size of port ``name``."""
    return CONTRACT[name].size
