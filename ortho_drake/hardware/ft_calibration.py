"""F/T calibration: the sensor's offset and the tool's mass and centre of mass, identified from
the wrist held still in a few poses (``ortho-drake ft-calibrate``).

With the tool touching nothing, the sensor reads the tool's weight in its frame S plus its own
offset: with g_S = R_SW g_W (R_SW from the arm's joint angles and the sensor's mounting),

    f_S   = m g_S + f_0,
    tau_S = c x (m g_S) + tau_0 = -[g_S]x (m c) + tau_0,

linear in (m, f_0) and in (m c, tau_0): two least-squares problems over the poses (the
standard gravity-compensation identification, e.g. Kubus, Kröger and Wahl, "On-line rigid
object recognition and pose estimation based on inertial parameters", IROS 2007, static
case). Three or more orientations of gravity in S that are not coplanar make both full rank;
the default poses tilt the tool 0.8 rad two ways and spin it about its axis.

The procedure (:func:`calibrate`): retract the drill ``RETRACT`` m back along the plan from q0
(so it touches nothing), visit each pose (``Ur5Link.move_to``: slow, within the joint-speed and
tool-speed limits, stopping on any fault), let it settle, average the box's readings, return to
q0, fit, and write the calibration file the scenario's ``tool.calibration`` then names
(``tool.py`` reads it).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydrake.math import RigidTransform

from ortho_drake.config.scenario import NetFtDriver
from ortho_drake.hardware.netft_rdt import (
    START_STREAMING,
    STOP,
    counts_per_unit,
    parse_record,
    request,
)
from ortho_drake.hardware.ur5_link import Ur5Link
from ortho_drake.robot.ur5_fk import sensor_rotation

GRAVITY_W = np.array([0.0, 0.0, -9.81])
RETRACT = 0.1  # m back along the plan from the entry point
# Default poses: offsets of the wrist joints (wrist 1, 2, 3) from the retracted configuration.
WRIST_OFFSETS = ((0.0, 0.0, 0.0), (0.0, 0.8, 0.0), (0.0, -0.8, 0.0), (0.0, 0.8, 1.6),
                 (0.0, 0.8, -1.6), (0.0, -0.8, 1.6), (0.4, 0.4, 3.0))
SETTLE = 0.5  # s still before a pose is read
READ_TIME = 0.5  # s of readings averaged per pose


@dataclass
class Calibration:
    """What the fit found, and how well the model explains the readings."""

    mass: float  # kg
    com_S: np.ndarray  # (3,) m
    offset_S: np.ndarray  # (6,) N, N*m
    residual_N: float  # RMS force residual over the poses
    residual_Nm: float  # RMS torque residual
    poses: list  # the joint angles read at, rad

    def write(self, path: str | Path) -> None:
        """The calibration file (``tool.py`` reads it)."""
        Path(path).write_text(yaml.safe_dump({
            "mass": float(self.mass), "com_S": [float(x) for x in self.com_S],
            "offset_S": [float(x) for x in self.offset_S],
            "residual_N": float(self.residual_N), "residual_Nm": float(self.residual_Nm),
            "poses": [[float(x) for x in q] for q in self.poses]}, sort_keys=False))


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def fit(wrenches_S: np.ndarray, R_SW: np.ndarray, poses=()) -> Calibration:
    """The least-squares offset, mass and centre of mass from the mean wrench (N x 6) read at
    N poses whose sensor rotations are R_SW (N x 3 x 3); ValueError if the poses do not tilt
    gravity enough in S to separate them."""
    wrenches_S, R_SW = np.asarray(wrenches_S, float), np.asarray(R_SW, float)
    g_S = np.einsum("nij,j->ni", R_SW, GRAVITY_W)
    n = len(g_S)
    A_f = np.zeros((3 * n, 4))
    A_t = np.zeros((3 * n, 6))
    for k in range(n):
        A_f[3 * k:3 * k + 3, 0] = g_S[k]
        A_f[3 * k:3 * k + 3, 1:] = np.eye(3)
        A_t[3 * k:3 * k + 3, :3] = -_skew(g_S[k])
        A_t[3 * k:3 * k + 3, 3:] = np.eye(3)
    for name, A in (("force", A_f), ("torque", A_t)):
        singular = np.linalg.svd(A, compute_uv=False)
        if singular[-1] < 1e-3 * singular[0]:
            raise ValueError(f"the poses do not separate the tool's {name} from the offset "
                             "(gravity in the sensor frame must point three ways that are not "
                             "coplanar): tilt the wrist more between poses")
    x_f, *_ = np.linalg.lstsq(A_f, wrenches_S[:, :3].ravel(), rcond=None)
    x_t, *_ = np.linalg.lstsq(A_t, wrenches_S[:, 3:].ravel(), rcond=None)
    mass = float(x_f[0])
    com = x_t[:3] / mass if mass > 1e-6 else np.zeros(3)
    residual_f = A_f @ x_f - wrenches_S[:, :3].ravel()
    residual_t = A_t @ x_t - wrenches_S[:, 3:].ravel()
    return Calibration(mass, com, np.r_[x_f[1:], x_t[3:]],
                       float(np.sqrt(np.mean(residual_f ** 2))),
                       float(np.sqrt(np.mean(residual_t ** 2))), [list(q) for q in poses])


class NetFtReader:
    """A plain RDT client of the Net F/T box (``hardware/netft_rdt.py`` has the protocol), for
    reading outside a trial: the mean wrench over a stretch of records."""

    def __init__(self, config: NetFtDriver):
        self.address = (config.address, config.port)
        self.scale = 1.0 / counts_per_unit(config)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setblocking(False)

    def start(self) -> None:
        self.socket.sendto(request(START_STREAMING), self.address)

    def close(self) -> None:
        self.socket.sendto(request(STOP), self.address)
        self.socket.close()

    def drain(self) -> list[tuple[int, np.ndarray]]:
        """(status word, wrench) of every record that has arrived."""
        records = []
        while True:
            try:
                data = self.socket.recv(64)
            except (BlockingIOError, InterruptedError):
                return records
            try:
                _, _, status, counts = parse_record(data)
            except ValueError:
                continue
            records.append((status, counts * self.scale))


def calibrate(link: Ur5Link, reader: NetFtReader, q0: np.ndarray, X_WT: RigidTransform,
              R_FS: np.ndarray, poses: list | None = None, log=print) -> Calibration:
    """The module docstring's procedure; ``poses`` (joint angles, rad) replaces the default
    ones. Returns the fit (the caller writes it)."""
    from ortho_drake.robot.ur5_ik import solve_initial_configuration  # the IK needs a solver: here

    link.wait_for_status()
    if poses is None:
        retract = RigidTransform(X_WT.rotation(),
                                 X_WT.translation() - RETRACT * X_WT.rotation().col(2))
        q_retract = solve_initial_configuration(retract, q0)
        poses = [q_retract + np.r_[0.0, 0.0, 0.0, offsets] for offsets in WRIST_OFFSETS]
    else:
        q_retract = None
    reader.start()
    means, rotations = [], []
    if q_retract is not None:
        log("retracting the drill 0.1 m along the plan")
        link.move_to(q_retract)
    for i, q in enumerate(poses):
        log(f"pose {i + 1}/{len(poses)}: {np.round(q, 3).tolist()}")
        link.move_to(q)
        link.settle(SETTLE)
        reader.drain()  # what came while moving
        start, readings = link.now(), []
        while link.now() - start < READ_TIME:
            link.tick(np.zeros(6))
            readings += [w for status, w in reader.drain() if status == 0]
        if not readings:
            raise RuntimeError(f"no good Net F/T record at pose {i + 1} (the box streams to "
                               f"{reader.address}; check hardware.ft)")
        means.append(np.mean(readings, axis=0))
        rotations.append((sensor_rotation(link.q) @ R_FS).T)
    log("back to q0")
    if q_retract is not None:
        link.move_to(q_retract)
    link.move_to(q0)
    reader.close()
    return fit(np.array(means), np.array(rotations), poses)

