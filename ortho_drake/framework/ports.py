"""The port contract: every port that joins the station, the controller and the participant
of a trial, with its size, unit and frame, which side makes it and which reads it.

The trial connects these by name (``builders/trial.py``); the fault injector and the safety
supervisor take their sizes from here, ``docs/architecture.md``'s tables list the same ports
(tests/test_architecture.py checks both against this and against the built Diagrams).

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


STATION, CONTROLLER, PARTICIPANT = "station", "controller", "participant"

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
    Port("gaze.status", 3, "s, counts", STATION, CONTROLLER),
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
CONTRACT = {port.name: port for port in (*DEVICE_PORTS, *PARTICIPANT_PORTS, *TRUTH_PORTS)}


def size(name: str) -> int:
    """The contract's size of port ``name``."""
    return CONTRACT[name].size
