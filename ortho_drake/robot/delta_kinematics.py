"""Closed-form kinematics and lumped dynamics of the omega.3 as a rotary delta (paper eq. 5).

Geometry. The omega.3's linkage dimensions are unpublished; we scale the published Novint
Falcon delta (libnifalcon, after Stamper's thesis: upper arm a = 0.060 m, parallelogram
b = 0.1025 m, legs at 90°, -30°, -150°) by ``DeviceConfig.geometry_scale`` (1.6), which gives
a reachable cylinder of about Ø160 mm x 110 mm, the omega.3's published workspace
(tests/test_haptic_plant.py checks it).

Frames. H is the device base: origin at the centre of the motor circle, +z pointing down, so
the drilling axis of the paper's task frame is +z. Positions here are in H.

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
    g(theta) = -J^T m g z - (m_arm/2 + m_par/2) a g cos(theta_i).

The math is compiled with numba (scalar arithmetic on small arrays, no fast-math, so the
floating-point operations are those written here): one device step, ``step``, is a single
call from the 1 kHz LeafSystem. ``DeltaMechanism`` wraps the same functions for everything
else (initial inverse kinematics, tests), so there is one implementation.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ortho_drake.config.scenario import DeviceConfig

_PHI = np.radians([90.0, -30.0, -150.0])
_U = np.stack([np.cos(_PHI), np.sin(_PHI), np.zeros(3)], axis=1)  # radial unit vectors u_i
_UX, _UY = _U[:, 0].copy(), _U[:, 1].copy()
# Indices into the parameter vector of ``step`` (see ``DeltaMechanism.step_parameters``).
(A, B, E, MASS, I_ARM, ARM_MOMENT, GRAVITY, LOWER, UPPER, LIMIT_K, LIMIT_D, JOINT_D,
 COMPENSATE, MAX_FORCE, H) = range(15)


@njit(cache=True)
def inv3(m: np.ndarray) -> np.ndarray:
    """Inverse of a 3x3 matrix (cofactors); all NaN if it is singular."""
    a, b, c = m[0, 0], m[0, 1], m[0, 2]
    d, e, f = m[1, 0], m[1, 1], m[1, 2]
    g, h, i = m[2, 0], m[2, 1], m[2, 2]
    A_, B_, C_ = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A_ + b * B_ + c * C_
    out = np.empty((3, 3))
    if det == 0.0:
        out[:] = np.nan
        return out
    k = 1.0 / det
    out[0, 0], out[0, 1], out[0, 2] = A_ * k, (c * h - b * i) * k, (b * f - c * e) * k
    out[1, 0], out[1, 1], out[1, 2] = B_ * k, (a * i - c * g) * k, (c * d - a * f) * k
    out[2, 0], out[2, 1], out[2, 2] = C_ * k, (b * g - a * h) * k, (a * e - b * d) * k
    return out


@njit(cache=True)
def solve3(m: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """m^-1 rhs for a 3x3 m."""
    inv = inv3(m)
    out = np.empty(3)
    for r in range(3):
        out[r] = inv[r, 0] * rhs[0] + inv[r, 1] * rhs[1] + inv[r, 2] * rhs[2]
    return out


@njit(cache=True)
def legs(theta: np.ndarray, a: float, e: float) -> np.ndarray:
    """Per leg (rows): c_i (3) and dc_i/dtheta_i (3)."""
    out = np.empty((3, 6))
    for i in range(3):
        ct, st = np.cos(theta[i]), np.sin(theta[i])
        ux, uy = _UX[i], _UY[i]
        out[i, 0], out[i, 1], out[i, 2] = (e + a * ct) * ux, (e + a * ct) * uy, a * st
        out[i, 3], out[i, 4], out[i, 5] = -a * st * ux, -a * st * uy, a * ct
    return out


@njit(cache=True)
def forward(theta: np.ndarray, a: float, b: float, e: float) -> np.ndarray:
    """Effector position p_HE (m) for joint angles theta (rad); NaN if it does not assemble."""
    c = legs(theta, a, e)
    # Subtracting sphere 0 from spheres 1 and 2 leaves two planes; their line runs along
    # n = (c1 - c0) x (c2 - c0) through the point x0 of the plane through c0 normal to n.
    ux, uy, uz = c[1, 0] - c[0, 0], c[1, 1] - c[0, 1], c[1, 2] - c[0, 2]
    vx, vy, vz = c[2, 0] - c[0, 0], c[2, 1] - c[0, 1], c[2, 2] - c[0, 2]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    norm = np.sqrt(nx * nx + ny * ny + nz * nz)
    nx, ny, nz = nx / norm, ny / norm, nz / norm
    s0 = c[0, 0] * c[0, 0] + c[0, 1] * c[0, 1] + c[0, 2] * c[0, 2]
    rows = np.array([[2 * ux, 2 * uy, 2 * uz], [2 * vx, 2 * vy, 2 * vz], [nx, ny, nz]])
    rhs = np.array([c[1, 0] * c[1, 0] + c[1, 1] * c[1, 1] + c[1, 2] * c[1, 2] - s0,
                    c[2, 0] * c[2, 0] + c[2, 1] * c[2, 1] + c[2, 2] * c[2, 2] - s0,
                    nx * c[0, 0] + ny * c[0, 1] + nz * c[0, 2]])
    x0 = solve3(rows, rhs)
    dx, dy, dz = x0[0] - c[0, 0], x0[1] - c[0, 1], x0[2] - c[0, 2]
    half_b = dx * nx + dy * ny + dz * nz
    disc = half_b * half_b - (dx * dx + dy * dy + dz * dz - b * b)
    out = np.empty(3)
    if disc < 0.0:
        out[:] = np.nan
        return out
    t = -half_b + np.sqrt(disc) if nz > 0 else -half_b - np.sqrt(disc)
    out[0], out[1], out[2] = x0[0] + t * nx, x0[1] + t * ny, x0[2] + t * nz
    return out


@njit(cache=True)
def kinematics(theta: np.ndarray, p: np.ndarray, a: float, e: float):
    """(J, R^-1, legs) at a state (theta, p = forward(theta)): J with xdot = J thetadot, R the
    constraint matrix with rows (p - c_i), legs as ``legs``."""
    c = legs(theta, a, e)
    R = np.empty((3, 3))
    for i in range(3):
        R[i, 0], R[i, 1], R[i, 2] = p[0] - c[i, 0], p[1] - c[i, 1], p[2] - c[i, 2]
    R_inv = inv3(R)
    Bv = np.empty(3)
    for i in range(3):
        Bv[i] = R[i, 0] * c[i, 3] + R[i, 1] * c[i, 4] + R[i, 2] * c[i, 5]
    J = np.empty((3, 3))
    for r in range(3):
        J[r, 0], J[r, 1], J[r, 2] = R_inv[r, 0] * Bv[0], R_inv[r, 1] * Bv[1], R_inv[r, 2] * Bv[2]
    return J, R_inv, c


@njit(cache=True)
def bias_acceleration(R_inv: np.ndarray, c: np.ndarray, thetadot: np.ndarray, p: np.ndarray,
                      xdot: np.ndarray, e: float) -> np.ndarray:
    """Jdot thetadot: the effector acceleration at zero joint acceleration (from the
    constraint differentiated twice: R xddot = B thetaddot + h)."""
    h = np.empty(3)
    for i in range(3):
        cx, cy, cz, dcx, dcy, dcz = c[i, 0], c[i, 1], c[i, 2], c[i, 3], c[i, 4], c[i, 5]
        w = thetadot[i]
        rx, ry, rz = xdot[0] - dcx * w, xdot[1] - dcy * w, xdot[2] - dcz * w
        # ddc = -a (cos u + sin z) = -(c - e u).
        ddx, ddy, ddz = -(cx - e * _UX[i]), -(cy - e * _UY[i]), -cz
        h[i] = (-(rx * rx + ry * ry + rz * rz)
                + ((p[0] - cx) * ddx + (p[1] - cy) * ddy + (p[2] - cz) * ddz) * w * w)
    out = np.empty(3)
    for r in range(3):
        out[r] = R_inv[r, 0] * h[0] + R_inv[r, 1] * h[1] + R_inv[r, 2] * h[2]
    return out


@njit(cache=True)
def gravity_torque(theta: np.ndarray, J: np.ndarray, m: float, gravity: float,
                   arm_moment: float) -> np.ndarray:
    """g(theta) of eq. 5: the joint torques that gravity must be opposed with."""
    # J^T (m g z) is m g times J's last row.
    mg, ag = m * gravity, arm_moment * gravity
    out = np.empty(3)
    for k in range(3):
        out[k] = -(mg * J[2, k] + ag * np.cos(theta[k]))
    return out


@njit(cache=True)
def mass_matrix(J: np.ndarray, m: float, inertia: float) -> np.ndarray:
    """M(theta) = I_arm + m J^T J."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = ((inertia if i == j else 0.0)
                         + m * (J[0, i] * J[0, j] + J[1, i] * J[1, j] + J[2, i] * J[2, j]))
    return out


@njit(cache=True)
def transpose_times(J: np.ndarray, f: np.ndarray) -> np.ndarray:
    """J^T f for a 3x3 J."""
    out = np.empty(3)
    for k in range(3):
        out[k] = J[0, k] * f[0] + J[1, k] * f[1] + J[2, k] * f[2]
    return out


@njit(cache=True)
def times(J: np.ndarray, v: np.ndarray) -> np.ndarray:
    """J v for a 3x3 J."""
    out = np.empty(3)
    for r in range(3):
        out[r] = J[r, 0] * v[0] + J[r, 1] * v[1] + J[r, 2] * v[2]
    return out


@njit(cache=True)
def limit_force(f_cmd: np.ndarray, max_force: float):
    """The SDK's force ceiling: the command scaled down to ``max_force`` if its norm is above
    it (direction kept), and whether it was."""
    norm = np.sqrt(f_cmd[0] ** 2 + f_cmd[1] ** 2 + f_cmd[2] ** 2)
    if norm > max_force:
        return f_cmd * (max_force / norm), True
    return f_cmd.copy(), False


@njit(cache=True)
def step(theta: np.ndarray, thetadot: np.ndarray, f_cmd: np.ndarray, f_ext: np.ndarray,
         q: np.ndarray):
    """One semi-implicit Euler step of eq. 5 with the SDK's command path (see
    systems/station/haptic_plant.py): the command limited to the force ceiling, tau = J^T f +
    g(theta) (with gravity compensation), the joint-limit stops and viscous friction. ``q`` holds
    the parameters (indices ``A`` ... ``H``). Returns (theta, thetadot, p_HE, xdot, saturated)."""
    a, e = q[A], q[E]
    p = forward(theta, a, q[B], e)
    J, R_inv, c = kinematics(theta, p, a, e)
    f_dev, saturated = limit_force(f_cmd, q[MAX_FORCE])
    xdot = times(J, thetadot)
    g = gravity_torque(theta, J, q[MASS], q[GRAVITY], q[ARM_MOMENT])
    tau = transpose_times(J, f_dev)
    tau_ext = transpose_times(J, f_ext)
    coriolis = transpose_times(J, bias_acceleration(R_inv, c, thetadot, p, xdot, e))
    rhs = np.empty(3)
    for k in range(3):
        # Joint-limit stops: one-sided spring-damper beyond each limit.
        over = min(theta[k] - q[LOWER], 0.0) + max(theta[k] - q[UPPER], 0.0)
        stop = q[LIMIT_K] * over + (q[LIMIT_D] * thetadot[k] if over != 0.0 else 0.0)
        rhs[k] = (tau[k] + (g[k] if q[COMPENSATE] != 0.0 else 0.0) + tau_ext[k]
                  - q[JOINT_D] * thetadot[k] - stop - q[MASS] * coriolis[k] - g[k])
    acc = solve3(mass_matrix(J, q[MASS], q[I_ARM]), rhs)
    thetadot_new = thetadot + q[H] * acc
    theta_new = theta + q[H] * thetadot_new
    p_new = forward(theta_new, a, q[B], e)
    J_new, _, _ = kinematics(theta_new, p_new, a, e)
    return theta_new, thetadot_new, p_new, times(J_new, thetadot_new), saturated


class DeltaMechanism:
    """Closed-form kinematics and lumped dynamics of the delta; positions in the base frame H.
    Methods take and return numpy arrays (matrices 3x3)."""

    def __init__(self, config: DeviceConfig):
        s = config.geometry_scale
        self.config = config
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

    def step_parameters(self) -> np.ndarray:
        """The parameter vector of ``step``."""
        c = self.config
        q = np.empty(15)
        q[[A, B, E, MASS, I_ARM, ARM_MOMENT, GRAVITY]] = (
            self.a, self.b, self.e, self.m, self.I_arm, self.arm_moment, self.gravity)
        q[[LOWER, UPPER, LIMIT_K, LIMIT_D, JOINT_D, COMPENSATE, MAX_FORCE, H]] = (
            c.joint_lower, c.joint_upper, c.limit_stiffness, c.limit_damping, c.joint_damping,
            float(c.gravity_compensation), c.max_force, c.time_step)
        return q

    def forward(self, theta) -> np.ndarray:
        """Effector position p_HE (m) for joint angles theta (rad); raises if not assembled."""
        p = forward(np.asarray(theta, dtype=float), self.a, self.b, self.e)
        if np.isnan(p[0]):
            raise ValueError(f"delta forward kinematics: theta = {list(theta)} does not assemble")
        return p

    def inverse(self, p_HE: np.ndarray) -> np.ndarray:
        """Joint angles (rad, elbow-out branch) for effector position p_HE; raises if outside
        the reachable set."""
        p = np.asarray(p_HE, dtype=float)
        theta = np.empty(3)
        for i in range(3):
            d = p - self.e * _U[i]
            A_, B_ = d @ _U[i], d[2]
            C_ = (d @ d + self.a**2 - self.b**2) / (2.0 * self.a)
            r = math.hypot(A_, B_)
            if r == 0.0 or abs(C_) > r:
                raise ValueError(f"delta inverse kinematics: p_HE = {p} is out of reach")
            theta[i] = math.atan2(B_, A_) - math.acos(C_ / r)
        return theta

    def kinematics(self, theta, p):
        """(J, R^-1, legs) at a state (theta, p = forward(theta)), see ``kinematics``."""
        return kinematics(np.asarray(theta, dtype=float), np.asarray(p, dtype=float), self.a,
                          self.e)

    def jacobian(self, theta) -> np.ndarray:
        """J(theta) with xdot = J thetadot (3x3)."""
        return self.kinematics(theta, self.forward(theta))[0]

    def bias_acceleration(self, kinematics_, thetadot, p, xdot) -> np.ndarray:
        """Jdot thetadot at a state; ``kinematics_`` is ``kinematics(theta, p)``."""
        _, R_inv, c = kinematics_
        return bias_acceleration(R_inv, c, np.asarray(thetadot, dtype=float),
                                 np.asarray(p, dtype=float), np.asarray(xdot, dtype=float),
                                 self.e)

    def gravity_torque(self, theta, J) -> np.ndarray:
        """g(theta) of eq. 5."""
        return gravity_torque(np.asarray(theta, dtype=float), np.asarray(J, dtype=float),
                              self.m, self.gravity, self.arm_moment)

    def mass_matrix(self, J) -> np.ndarray:
        """M(theta) = I_arm + m J^T J."""
        return mass_matrix(np.asarray(J, dtype=float), self.m, self.I_arm)
