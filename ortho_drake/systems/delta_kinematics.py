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

Everything is written in scalar arithmetic on 3-tuples and row lists on purpose: it runs several
times per 1 kHz step, where numpy's per-call overhead on 3-vectors dominated the simulation.
Matrices are lists of rows; wrap them in ``numpy.array`` for linear algebra elsewhere.
"""

from __future__ import annotations

import math

import numpy as np

from ortho_drake.scenario import DeviceConfig

_PHI = np.radians([90.0, -30.0, -150.0])
_U = np.stack([np.cos(_PHI), np.sin(_PHI), np.zeros(3)], axis=1)  # radial unit vectors u_i
_UX, _UY = tuple(float(v) for v in _U[:, 0]), tuple(float(v) for v in _U[:, 1])


def inv3(m) -> list[list[float]]:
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


def solve3(m, rhs) -> tuple[float, float, float]:
    """m^-1 rhs for a 3x3 m given as rows."""
    inv = inv3(m)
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

    def forward(self, theta) -> tuple[float, float, float]:
        """Effector position p_HE (m) for joint angles theta (rad); raises if not assembled."""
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
        x0 = solve3(rows, rhs)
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

    def kinematics(self, theta, p) -> tuple[list, list, list]:
        """(J, R^-1, legs) at a state (theta, p = forward(theta)): J with xdot = J thetadot,
        R the constraint matrix with rows (p - c_i), legs the (c_i, dc_i/dtheta_i) 6-tuples."""
        legs = self._legs(theta)
        R = [(p[0] - c[0], p[1] - c[1], p[2] - c[2]) for c in legs]
        R_inv = inv3(R)
        B = [R[i][0] * legs[i][3] + R[i][1] * legs[i][4] + R[i][2] * legs[i][5]
             for i in range(3)]
        J = [[R_inv[r][0] * B[0], R_inv[r][1] * B[1], R_inv[r][2] * B[2]] for r in range(3)]
        return J, R_inv, legs

    def jacobian(self, theta) -> list[list[float]]:
        """J(theta) with xdot = J thetadot (3x3, rows)."""
        return self.kinematics(theta, self.forward(theta))[0]

    def bias_acceleration(self, kinematics, thetadot, p, xdot) -> list[float]:
        """Jdot thetadot: the effector acceleration at zero joint acceleration (from the
        constraint differentiated twice: R xddot = B thetaddot + h); ``kinematics`` is
        ``kinematics(theta, p)``."""
        _, R_inv, legs = kinematics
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

    def gravity_torque(self, theta, J) -> list[float]:
        """g(theta) of eq. 5: the joint torques that gravity must be opposed with."""
        # J^T (m g z) is m g times J's last row.
        mg, ag = self.m * self.gravity, self.arm_moment * self.gravity
        return [-(mg * J[2][k] + ag * math.cos(theta[k])) for k in range(3)]

    def mass_matrix(self, J) -> list[list[float]]:
        """M(theta) = I_arm + m J^T J (rows)."""
        m, inertia = self.m, self.I_arm
        return [[(inertia if i == j else 0.0)
                 + m * (J[0][i] * J[0][j] + J[1][i] * J[1][j] + J[2][i] * J[2][j])
                 for j in range(3)] for i in range(3)]


def transpose_times(J, f) -> list[float]:
    """J^T f for a 3x3 J given as rows."""
    return [J[0][k] * f[0] + J[1][k] * f[1] + J[2][k] * f[2] for k in range(3)]


def times(J, v) -> list[float]:
    """J v for a 3x3 J given as rows."""
    return [J[r][0] * v[0] + J[r][1] * v[1] + J[r][2] * v[2] for r in range(3)]
