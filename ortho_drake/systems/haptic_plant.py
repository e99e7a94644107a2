"""The simulated Force Dimension omega.3: a 3-DOF rotary delta mechanism (paper eq. 5).

Geometry. The omega.3's linkage dimensions are unpublished; we scale the published Novint
Falcon delta (libnifalcon, after Stamper's thesis: upper arm a = 0.060 m, parallelogram
b = 0.1025 m, legs at 90°, -30°, -150°) by ``DeviceConfig.geometry_scale`` (1.6), which gives
a reachable cylinder of about Ø160 mm x 110 mm, the omega.3's published workspace
(tests/test_haptic_plant.py checks it).

Frames. H is the device base: origin at the centre of the motor circle, +z pointing down, so
the drilling axis of the paper's task frame is +z. The task frame T has the axes of H and its
origin at ``DeviceConfig.p_HTo``, the handle position that corresponds to the entry point.
All outputs are in T.

Kinematics. Leg i has its motor axis tangent to the base circle at angle phi_i; the upper arm
turns in the plane spanned by the radial unit vector u_i and z. With e = R - r (base radius
minus effector radius) the effector position x satisfies, for each leg,

    |x - c_i(theta_i)|^2 = b^2,   c_i = e u_i + a (cos theta_i u_i + sin theta_i z),

so forward kinematics is the intersection of three spheres (closed form, the lower of the two
solutions) and inverse kinematics is one equation A cos(theta) + B sin(theta) = C per leg
(closed form, the elbow-out branch). Differentiating the constraint gives A(x, theta) xdot =
B(x, theta) thetadot, so J = A^-1 B.

Dynamics (lumped-mass model, as is standard for delta robots since Codourey). Each upper arm is
a uniform rod (inertia m_arm a^2 / 3) plus its motor rotor; each parallelogram's mass is split
half to the elbow (adding m_par/2 a^2 to the arm) and half to the effector, which with the
platform and handle is one point mass m = m_eff + 3 m_par / 2. Then

    M(theta) = I_arm + m J^T J,   C(theta, thetadot) thetadot = m J^T (Jdot thetadot),
    g(theta) = -J^T m g z - (m_arm/2 + m_par/2) a g cos(theta_i),

and M thetaddot + C thetadot + g = tau_ext + tau (paper eq. 5) with tau_ext = J^T f_ext. Joint
limits are unilateral spring-dampers; joints have viscous friction.

Command. As the real device's SDK (``dhdSetForce``), the plant takes a Cartesian force command
on the handle, limits its norm to the device's ceiling (12 N), maps it through J^T and adds
gravity compensation g(theta). So the paper's u = J^T(...) + g(theta) is split between the
controller (the bracket) and this device model (J^T and g), as on the hardware.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import DeviceConfig

_PHI = np.radians([90.0, -30.0, -150.0])
_U = np.stack([np.cos(_PHI), np.sin(_PHI), np.zeros(3)], axis=1)  # radial unit vectors u_i
_UX, _UY = tuple(float(v) for v in _U[:, 0]), tuple(float(v) for v in _U[:, 1])


def _inv3(m) -> list[list[float]]:
    """Inverse of a 3x3 matrix given as rows (cofactors)."""
    (a, b, c), (d, e, f), (g, h, i) = m
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    if det == 0.0:
        raise ValueError("delta kinematics: singular configuration")
    k = 1.0 / det
    return [[A * k, (c * h - b * i) * k, (b * f - c * e) * k],
            [B * k, (a * i - c * g) * k, (c * d - a * f) * k],
            [C * k, (b * g - a * h) * k, (a * e - b * d) * k]]


def _solve3(m, rhs) -> tuple[float, float, float]:
    inv = _inv3(m)
    return tuple(inv[r][0] * rhs[0] + inv[r][1] * rhs[1] + inv[r][2] * rhs[2] for r in range(3))


class DeltaMechanism:
    """Closed-form kinematics and lumped dynamics of the delta; positions in the base frame H."""

    def __init__(self, config: DeviceConfig):
        s = config.geometry_scale
        self.a = config.upper_arm * s
        self.b = config.parallelogram * s
        self.e = config.radius_offset * s
        self.lower = config.joint_lower
        self.upper = config.joint_upper
        self.m = config.effector_mass + 1.5 * config.parallelogram_mass
        self.I_arm = (config.motor_inertia + config.arm_mass * self.a**2 / 3.0
                      + 0.5 * config.parallelogram_mass * self.a**2)
        self.arm_moment = (0.5 * config.arm_mass + 0.5 * config.parallelogram_mass) * self.a
        self.gravity = config.gravity

    # The kinematics below are written in scalar arithmetic on purpose: they run several times
    # per 1 kHz step, and numpy's per-call overhead on 3-vectors dominated the simulation.

    def _legs(self, theta):
        """Per leg: (c_i, dc_i/dtheta_i) as 3-tuples."""
        a, e = self.a, self.e
        legs = []
        for i in range(3):
            ct, st = math.cos(theta[i]), math.sin(theta[i])
            ux, uy = _UX[i], _UY[i]
            legs.append(((e + a * ct) * ux, (e + a * ct) * uy, a * st,
                         -a * st * ux, -a * st * uy, a * ct))
        return legs

    def elbow_centers(self, theta: np.ndarray) -> np.ndarray:
        """c_i(theta_i), 3x3, one row per leg."""
        return np.array([leg[:3] for leg in self._legs(theta)])

    def forward(self, theta: np.ndarray) -> np.ndarray:
        """Effector position p_HE (m) for joint angles theta (rad); raises if not assembled."""
        return np.array(self._forward(theta))

    def _forward(self, theta) -> tuple[float, float, float]:
        (c0x, c0y, c0z, *_), (c1x, c1y, c1z, *_), (c2x, c2y, c2z, *_) = self._legs(theta)
        # Subtracting sphere 0 from spheres 1 and 2 leaves two planes; their line runs along
        # n = (c1 - c0) x (c2 - c0) through the point x0 of the plane through c0 normal to n.
        ux, uy, uz = c1x - c0x, c1y - c0y, c1z - c0z
        vx, vy, vz = c2x - c0x, c2y - c0y, c2z - c0z
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        s0 = c0x * c0x + c0y * c0y + c0z * c0z
        rows = ((2 * ux, 2 * uy, 2 * uz), (2 * vx, 2 * vy, 2 * vz), (nx, ny, nz))
        rhs = (c1x * c1x + c1y * c1y + c1z * c1z - s0, c2x * c2x + c2y * c2y + c2z * c2z - s0,
               nx * c0x + ny * c0y + nz * c0z)
        x0 = _solve3(rows, rhs)
        dx, dy, dz = x0[0] - c0x, x0[1] - c0y, x0[2] - c0z
        half_b = dx * nx + dy * ny + dz * nz
        disc = half_b * half_b - (dx * dx + dy * dy + dz * dz - self.b * self.b)
        if disc < 0.0:
            raise ValueError(f"delta forward kinematics: theta = {list(theta)} does not assemble")
        t = -half_b + math.sqrt(disc) if nz > 0 else -half_b - math.sqrt(disc)
        return x0[0] + t * nx, x0[1] + t * ny, x0[2] + t * nz

    def inverse(self, p_HE: np.ndarray) -> np.ndarray:
        """Joint angles (rad, elbow-out branch) for effector position p_HE; raises if outside
        the reachable set."""
        p = np.asarray(p_HE, dtype=float)
        theta = np.empty(3)
        for i in range(3):
            d = p - self.e * _U[i]
            A, B = d @ _U[i], d[2]
            C = (d @ d + self.a**2 - self.b**2) / (2.0 * self.a)
            r = math.hypot(A, B)
            if r == 0.0 or abs(C) > r:
                raise ValueError(f"delta inverse kinematics: p_HE = {p} is out of reach")
            theta[i] = math.atan2(B, A) - math.acos(C / r)
        return theta

    def _kinematics(self, theta, p) -> tuple[list, list, list]:
        """(J, R^-1, legs) as nested lists at a state, R the constraint matrix with rows
        (p - c_i)."""
        legs = self._legs(theta)
        R = [(p[0] - c[0], p[1] - c[1], p[2] - c[2]) for c in legs]
        R_inv = _inv3(R)
        B = [R[i][0] * legs[i][3] + R[i][1] * legs[i][4] + R[i][2] * legs[i][5]
             for i in range(3)]
        J = [[R_inv[r][0] * B[0], R_inv[r][1] * B[1], R_inv[r][2] * B[2]] for r in range(3)]
        return J, R_inv, legs

    def kinematics(self, theta, p) -> tuple[np.ndarray, np.ndarray]:
        """(J, R^-1) at a state, R the constraint matrix with rows (p - c_i)."""
        J, R_inv, _ = self._kinematics(theta, p)
        return np.array(J), np.array(R_inv)

    def jacobian(self, theta: np.ndarray, p: np.ndarray | None = None) -> np.ndarray:
        """J(theta) with xdot = J thetadot (3x3)."""
        p = self._forward(theta) if p is None else p
        return self.kinematics(theta, p)[0]

    def _bias(self, legs, thetadot, p, xdot, R_inv) -> list[float]:
        h = []
        for i in range(3):
            cx, cy, cz, dcx, dcy, dcz = legs[i]
            w = thetadot[i]
            rx, ry, rz = xdot[0] - dcx * w, xdot[1] - dcy * w, xdot[2] - dcz * w
            # ddc = -a (cos u + sin z) = -(c - e u).
            ddx, ddy, ddz = -(cx - self.e * _UX[i]), -(cy - self.e * _UY[i]), -cz
            h.append(-(rx * rx + ry * ry + rz * rz)
                     + ((p[0] - cx) * ddx + (p[1] - cy) * ddy + (p[2] - cz) * ddz) * w * w)
        return [R_inv[r][0] * h[0] + R_inv[r][1] * h[1] + R_inv[r][2] * h[2] for r in range(3)]

    def bias_acceleration(self, theta, thetadot, p, xdot,
                          R_inv: np.ndarray | None = None) -> np.ndarray:
        """Jdot thetadot: the effector acceleration at zero joint acceleration (from the
        constraint differentiated twice: R xddot = B thetaddot + h)."""
        _, R_inv_state, legs = self._kinematics(theta, p)
        R_inv = R_inv_state if R_inv is None else np.asarray(R_inv).tolist()
        return np.array(self._bias(legs, thetadot, p, xdot, R_inv))

    def gravity_torque(self, theta: np.ndarray, J: np.ndarray) -> np.ndarray:
        """g(theta) of eq. 5: the joint torques that gravity must be opposed with."""
        return np.array(self._gravity(theta, np.asarray(J).tolist()))

    def _gravity(self, theta, J) -> list[float]:
        # J^T (m g z) is m g times J's last row.
        mg, ag = self.m * self.gravity, self.arm_moment * self.gravity
        return [-(mg * J[2][k] + ag * math.cos(theta[k])) for k in range(3)]

    def mass_matrix(self, J: np.ndarray) -> np.ndarray:
        return np.array(self._mass(np.asarray(J).tolist()))

    def _mass(self, J) -> list[list[float]]:
        m, inertia = self.m, self.I_arm
        return [[(inertia if i == j else 0.0)
                 + m * (J[0][i] * J[0][j] + J[1][i] * J[1][j] + J[2][i] * J[2][j])
                 for j in range(3)] for i in range(3)]


def _transpose_times(J, f) -> list[float]:
    """J^T f for a 3x3 J given as rows."""
    return [J[0][k] * f[0] + J[1][k] * f[1] + J[2][k] * f[2] for k in range(3)]


def _times(J, v) -> list[float]:
    return [J[r][0] * v[0] + J[r][1] * v[1] + J[r][2] * v[2] for r in range(3)]


class HapticPlant(LeafSystem):
    """omega.3 device dynamics with the SDK's force interface, stepped at ``time_step``.

    The state [theta, thetadot] advances by semi-implicit Euler at ``DeviceConfig.time_step``
    (1 ms, the device's servo rate); the handle position and velocity are kept in the discrete
    state too, so the outputs cost nothing to evaluate. The command read at step k is the one the
    controller produced at step k-1: the one-sample read-compute-write delay of the real loop.

    Input ports:
      - ``f_cmd_T`` (3): handle force command in T, N (as ``dhdSetForce``).
      - ``f_ext_T`` (3): force of the hand on the handle in T, N.
    Output ports:
      - ``x_T`` (3): handle position in T, m.   - ``xdot_T`` (3): handle velocity in T, m/s.
      - ``theta`` (3): joint angles, rad.        - ``force_saturated`` (1): 1 while the command
        norm exceeds ``max_force`` and is scaled down to it, else 0.

    A non-finite command or hand force raises (a simulation cannot continue from it); the
    controller upstream already zeroes its own output on bad input.
    """

    def __init__(self, config: DeviceConfig, x0_T: np.ndarray | None = None):
        super().__init__()
        self.config = config
        self.mech = DeltaMechanism(config)
        self.p_HTo = np.array(config.p_HTo, dtype=float)
        x0 = np.zeros(3) if x0_T is None else np.asarray(x0_T, dtype=float)
        theta0 = self.mech.inverse(self.p_HTo + x0)
        self._check_limits(theta0, "initial handle position")
        self._p_HTo = self.p_HTo.tolist()
        self._kin = None  # (theta, kinematics) of the last state, reused by the next step
        self._f_cmd = self.DeclareVectorInputPort("f_cmd_T", 3)
        self._f_ext = self.DeclareVectorInputPort("f_ext_T", 3)
        # State groups (each output port is one, so Drake serves the outputs without Python):
        # theta (3), thetadot (3), x_T (3), xdot_T (3), saturated (1).
        x_T0 = self.mech.forward(theta0) - self.p_HTo
        self._groups = [self.DeclareDiscreteState(v) for v in (
            theta0, np.zeros(3), x_T0, np.zeros(3), np.zeros(1))]
        self.DeclarePeriodicDiscreteUpdateEvent(config.time_step, 0.0, self._step)
        for name, group in (("theta", 0), ("x_T", 2), ("xdot_T", 3), ("force_saturated", 4)):
            self.DeclareStateOutputPort(name, self._groups[group])

    def _check_limits(self, theta, what):
        if np.any(theta < self.config.joint_lower) or np.any(theta > self.config.joint_upper):
            raise ValueError(
                f"{what}: joint angles {np.degrees(theta).round(2)} deg outside the limits "
                f"[{math.degrees(self.config.joint_lower):.1f}, "
                f"{math.degrees(self.config.joint_upper):.1f}] deg")

    def limited_command(self, f_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
        """The command after the device's force ceiling (direction kept) and whether it bit."""
        norm = math.sqrt(float(f_cmd[0]) ** 2 + float(f_cmd[1]) ** 2 + float(f_cmd[2]) ** 2)
        if norm > self.config.max_force:
            return f_cmd * (self.config.max_force / norm), True
        return f_cmd, False

    def acceleration(self, theta, thetadot, p, f_dev, f_ext, kinematics=None) -> list[float]:
        """thetaddot from eq. 5 with the device's command path and the joint-limit stops;
        ``f_dev`` is the handle force command after the ceiling (``limited_command``);
        ``kinematics`` is ``mech._kinematics(theta, p)`` if already known. Plain floats: this
        runs at 1 kHz, where numpy's per-call overhead on 3-vectors dominated."""
        mech, cfg = self.mech, self.config
        J, R_inv, legs = kinematics or mech._kinematics(theta, p)
        xdot = _times(J, thetadot)
        g = mech._gravity(theta, J)
        tau = _transpose_times(J, f_dev)
        tau_ext = _transpose_times(J, f_ext)
        bias = mech._bias(legs, thetadot, p, xdot, R_inv)
        coriolis = _transpose_times(J, bias)
        rhs = []
        for k in range(3):
            # Joint-limit stops: one-sided spring-damper beyond each limit.
            over = min(theta[k] - cfg.joint_lower, 0.0) + max(theta[k] - cfg.joint_upper, 0.0)
            stop = cfg.limit_stiffness * over + (cfg.limit_damping * thetadot[k] if over else 0.0)
            rhs.append(tau[k] + (g[k] if cfg.gravity_compensation else 0.0) + tau_ext[k]
                       - cfg.joint_damping * thetadot[k] - stop - mech.m * coriolis[k] - g[k])
        return list(_solve3(mech._mass(J), rhs))

    def _step(self, context, discrete_state):
        xd = context.get_discrete_state()
        theta, thetadot = xd.get_value(0).tolist(), xd.get_value(1).tolist()
        f_cmd = self._f_cmd.Eval(context)
        f_ext = self._f_ext.Eval(context).tolist()
        if not math.isfinite(f_cmd.sum() + sum(f_ext)):
            raise ValueError(f"HapticPlant: non-finite input f_cmd_T = {f_cmd}, "
                             f"f_ext_T = {f_ext} at t = {context.get_time()}")
        p = [x + o for x, o in zip(xd.get_value(2).tolist(), self._p_HTo, strict=True)]
        key = tuple(theta)
        kin = self._kin[1] if self._kin is not None and self._kin[0] == key else None
        h = self.config.time_step
        f_dev, saturated = self.limited_command(f_cmd)
        acc = self.acceleration(theta, thetadot, p, f_dev.tolist(), f_ext, kin)
        thetadot_new = [w + h * a for w, a in zip(thetadot, acc, strict=True)]
        theta_new = [q + h * w for q, w in zip(theta, thetadot_new, strict=True)]
        p_new = self.mech._forward(theta_new)
        kin_new = self.mech._kinematics(theta_new, p_new)
        self._kin = (tuple(theta_new), kin_new)
        discrete_state.set_value(0, theta_new)
        discrete_state.set_value(1, thetadot_new)
        discrete_state.set_value(2, [x - o for x, o in zip(p_new, self._p_HTo, strict=True)])
        discrete_state.set_value(3, _times(kin_new[0], thetadot_new))
        discrete_state.set_value(4, [float(saturated)])
