"""The UR5 (CB3) with an ATI Mini40 F/T sensor and a bone drill, as a URDF built from DH.

Drake's pip wheel ships no UR5 (its model package is downloaded at run time), so the project
ships ``ur5_drill.urdf``, written by :func:`ur5_urdf_text` from the published parameters
(universal_robot ROS description, UR5 CB3):

    DH d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m,
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]; masses 3.7, 8.393, 2.275, 1.219, 1.219, 0.1879 kg;
    joint speed limit 3.14 rad/s; effort 150 N*m (joints 1-3), 28 N*m (wrists).

URDF construction. With standard DH, T_{i-1,i} = Rz(q_i) F_i, F_i = Tz(d_i) Tx(a_i) Rx(alpha_i).
Link i's URDF frame is DH frame i-1 turned by q_i, so every joint turns about its own z axis
and joint i+1 sits at origin F_i in link i; the flange ``tool0`` is F_6 on link 6. Link inertias
are uniform solid cylinders of the published mass along each link's geometry (the ROS
description's inertias are themselves cylinder approximations); centres of mass at mid-link.

End effector (the paper's Fig. 5b design, dimensions assumed): on ``tool0``, the Mini40
(Ø40 x 12.2 mm, 0.05 kg) as body ``ft_sensor_link`` whose outer face is frame ``ft_sensor``
(S, z along the tool axis); welded to it by joint ``ft_sensor_joint`` the drill body ``drill``
(0.6 kg, Ø50 x 150 mm) with a Ø3 mm, 60 mm bit; frame ``drill_tip`` at the bit's tip, z along
the drilling axis (out of the tool). The simulated sensor does not read the weld's reaction: it
computes the tool's static equilibrium (``systems/station/ft_sensor.py``), which a test shows
equal to the reaction within 2e-3 N.

Visual geometry only, no collision geometry: the station holds nothing for the arm to touch
(the bone's contact is the drill-bone law's) and the cylinders overlap at the joints; without
proximity geometry the plant's step runs no geometry query (about 7 % of a trial's time).

Run ``python -m ortho_drake.models.ur5`` to rewrite the shipped file (a test checks it matches).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
DH_ALPHA = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
LINK_MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
VELOCITY_LIMIT = 3.14
EFFORT_LIMITS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
JOINT_NAMES = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
               "wrist_2_joint", "wrist_3_joint")
LINK_NAMES = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
              "wrist_2_link", "wrist_3_link")
LINK_RADII = (0.06, 0.054, 0.04, 0.035, 0.035, 0.032)

SENSOR_MASS, SENSOR_RADIUS, SENSOR_LENGTH = 0.05, 0.020, 0.0122  # ATI Mini40
DRILL_MASS, DRILL_RADIUS, DRILL_LENGTH = 0.6, 0.025, 0.150
BIT_RADIUS, BIT_LENGTH = 0.0015, 0.060
TOOL_TIP_OFFSET = DRILL_LENGTH + BIT_LENGTH  # drill_tip along z from ft_sensor


@dataclass(frozen=True)
class Ur5Model:
    """Where the model file is and the names a Diagram needs."""

    path: Path
    model_name: str = "ur5_drill"
    base_frame: str = "base_link"
    flange_frame: str = "tool0"
    sensor_frame: str = "ft_sensor"
    sensor_joint: str = "ft_sensor_joint"
    tool_body: str = "drill"
    tip_frame: str = "drill_tip"
    joint_names: tuple[str, ...] = JOINT_NAMES
    tool_mass: float = DRILL_MASS
    # Centre of mass of the tool (drill + bit) in the sensor frame S, m.
    p_SScm: tuple[float, float, float] = (0.0, 0.0, DRILL_LENGTH / 2)


def ur5_model() -> Ur5Model:
    """The shipped UR5 + drill model: its path and frame names."""
    return Ur5Model(path=Path(__file__).with_name("ur5_drill.urdf"))


def dh_transform(d: float, a: float, alpha: float, q: float) -> np.ndarray:
    """Standard DH: Rz(q) Tz(d) Tx(a) Rx(alpha) as a 4x4 matrix."""
    cq, sq, ca, sa = math.cos(q), math.sin(q), math.cos(alpha), math.sin(alpha)
    return np.array([[cq, -sq * ca, sq * sa, a * cq],
                     [sq, cq * ca, -cq * sa, a * sq],
                     [0.0, sa, ca, d],
                     [0.0, 0.0, 0.0, 1.0]])


def dh_forward(q) -> np.ndarray:
    """X_base,flange of the UR5 by the DH table (independent of the URDF)."""
    X = np.eye(4)
    for i in range(6):
        X = X @ dh_transform(DH_D[i], DH_A[i], DH_ALPHA[i], q[i])
    return X


def _rpy(alpha: float) -> str:
    return f"{alpha:.17g} 0 0"


def _cylinder_inertia(m: float, r: float, h: float) -> tuple[float, float]:
    return m * (3 * r * r + h * h) / 12.0, m * r * r / 2.0


def _fixed_joint(name: str, parent: str, child: str, origin: str) -> str:
    return f"""  <joint name="{name}" type="fixed">
    <parent link="{parent}"/><child link="{child}"/>
    <origin {origin}/>
  </joint>
"""


def _link(name: str, mass: float, com, axis_rpy: str, radius: float, length: float,
          color: str, geometry_origin: str) -> str:
    i_perp, i_axis = _cylinder_inertia(mass, radius, length)
    # Inertia about a cylinder along local z of the inertial frame.
    return f"""  <link name="{name}">
    <inertial>
      <origin xyz="{com[0]:.6g} {com[1]:.6g} {com[2]:.6g}" rpy="{axis_rpy}"/>
      <mass value="{mass}"/>
      <inertia ixx="{i_perp:.6g}" ixy="0" ixz="0" iyy="{i_perp:.6g}" iyz="0" izz="{i_axis:.6g}"/>
    </inertial>
    <visual>
      <origin {geometry_origin}/>
      <geometry><cylinder radius="{radius}" length="{length:.6g}"/></geometry>
      <material name="{color}"/>
    </visual>
  </link>
"""


def ur5_urdf_text() -> str:
    """The URDF of the UR5 + Mini40 + drill, from the DH table and published masses."""
    parts = ["""<?xml version="1.0"?>
<!-- Generated by ortho_drake/models/ur5.py from the UR5 (CB3) DH table; do not edit. -->
<robot name="ur5_drill">
  <material name="ur_grey"><color rgba="0.7 0.7 0.72 1"/></material>
  <material name="ur_blue"><color rgba="0.35 0.55 0.75 1"/></material>
  <material name="sensor_black"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="drill_white"><color rgba="0.95 0.95 0.95 1"/></material>
  <link name="base_link">
    <inertial><mass value="4.0"/>
      <inertia ixx="0.0061" ixy="0" ixz="0" iyy="0.0061" iyz="0" izz="0.0072"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><cylinder radius="0.075" length="0.06"/>
      </geometry><material name="ur_grey"/></visual>
  </link>
"""]
    parent = "base_link"
    for i in range(6):
        d, a = DH_D[i], DH_A[i]
        # Link i spans F_i: along z by d then along x by a. Its body is a cylinder over the
        # longer of the two offsets (along z for d, along x for a), at least 8 cm for the wrists.
        if abs(a) > abs(d):
            length = abs(a)
            com = (a / 2, 0.0, d)
            geom = f'xyz="{a / 2:.6g} 0 {d:.6g}" rpy="0 {math.pi / 2:.17g} 0"'
            axis_rpy = f"0 {math.pi / 2:.17g} 0"
        else:
            length = max(abs(d), 0.08)
            com = (0.0, 0.0, d / 2)
            geom = f'xyz="0 0 {d / 2:.6g}"'
            axis_rpy = "0 0 0"
        color = "ur_blue" if i % 2 == 0 else "ur_grey"
        parts.append(_link(LINK_NAMES[i], LINK_MASSES[i], com, axis_rpy, LINK_RADII[i], length,
                           color, geom))
        if i == 0:
            origin = 'xyz="0 0 0" rpy="0 0 0"'
        else:
            dp, ap, alp = DH_D[i - 1], DH_A[i - 1], DH_ALPHA[i - 1]
            origin = f'xyz="{ap:.17g} 0 {dp:.17g}" rpy="{_rpy(alp)}"'
        parts.append(f"""  <joint name="{JOINT_NAMES[i]}" type="revolute">
    <parent link="{parent}"/><child link="{LINK_NAMES[i]}"/>
    <origin {origin}/>
    <axis xyz="0 0 1"/>
    <limit lower="{-2 * math.pi:.17g}" upper="{2 * math.pi:.17g}" effort="{EFFORT_LIMITS[i]}"
           velocity="{VELOCITY_LIMIT}"/>
  </joint>
""")
        parts.append(f"""  <transmission name="{JOINT_NAMES[i]}_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="{JOINT_NAMES[i]}"><hardwareInterface>EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="{JOINT_NAMES[i]}_motor"><mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
""")
        parent = LINK_NAMES[i]
    d6, a6, al6 = DH_D[5], DH_A[5], DH_ALPHA[5]
    tip = TOOL_TIP_OFFSET
    parts.append(f"""  <link name="tool0"/>
{_fixed_joint("flange_joint", "wrist_3_link", "tool0",
               f'xyz="{a6:.17g} 0 {d6:.17g}" rpy="{_rpy(al6)}"')}  <link name="ft_sensor_link">
    <inertial><origin xyz="0 0 {SENSOR_LENGTH / 2:.6g}"/><mass value="{SENSOR_MASS}"/>
      <inertia ixx="5.6e-6" ixy="0" ixz="0" iyy="5.6e-6" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 {SENSOR_LENGTH / 2:.6g}"/>
      <geometry><cylinder radius="{SENSOR_RADIUS}" length="{SENSOR_LENGTH}"/></geometry>
      <material name="sensor_black"/></visual>
  </link>
{_fixed_joint("sensor_mount", "tool0", "ft_sensor_link", 'xyz="0 0 0"')}  <link name="ft_sensor"/>
{_fixed_joint("ft_sensor_frame", "ft_sensor_link", "ft_sensor",
               f'xyz="0 0 {SENSOR_LENGTH}"')}  <link name="drill">
    <inertial><origin xyz="0 0 {DRILL_LENGTH / 2:.6g}"/><mass value="{DRILL_MASS}"/>
      <inertia ixx="{_cylinder_inertia(DRILL_MASS, DRILL_RADIUS, DRILL_LENGTH)[0]:.6g}" ixy="0"
        ixz="0" iyy="{_cylinder_inertia(DRILL_MASS, DRILL_RADIUS, DRILL_LENGTH)[0]:.6g}" iyz="0"
        izz="{_cylinder_inertia(DRILL_MASS, DRILL_RADIUS, DRILL_LENGTH)[1]:.6g}"/></inertial>
    <visual><origin xyz="0 0 {DRILL_LENGTH / 2:.6g}"/>
      <geometry><cylinder radius="{DRILL_RADIUS}" length="{DRILL_LENGTH}"/></geometry>
      <material name="drill_white"/></visual>
    <visual><origin xyz="0 0 {DRILL_LENGTH + BIT_LENGTH / 2:.6g}"/>
      <geometry><cylinder radius="{BIT_RADIUS}" length="{BIT_LENGTH}"/></geometry>
      <material name="drill_white"/></visual>
  </link>
  <!-- The F/T sensor reads this weld's reaction wrench (tool on the sensor face). -->
{_fixed_joint("ft_sensor_joint", "ft_sensor", "drill", 'xyz="0 0 0"')}  <link name="drill_tip"/>
{_fixed_joint("drill_tip_frame", "drill", "drill_tip", f'xyz="0 0 {tip:.6g}"')}</robot>
""")
    return "".join(parts)


def add_ur5(plant):
    """Parses the UR5 + drill into ``plant`` and welds its base to the world; returns the
    model instance."""
    model = ur5_model()
    (instance,) = Parser(plant).AddModels(str(model.path))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(model.base_frame, instance))
    return instance


@functools.cache
def kinematic_ur5():
    """The finalized continuous MultibodyPlant of the UR5 + drill that every kinematic and
    inverse-dynamics model of the arm uses (the controller's servo and F/T transform, the
    simulated arm's joint controller, the initial inverse kinematics): parsed once per process
    and never changed after; each user makes its own Context."""
    plant = MultibodyPlant(0.0)
    add_ur5(plant)
    plant.Finalize()
    return plant


if __name__ == "__main__":
    path = ur5_model().path
    path.write_text(ur5_urdf_text())
    print(f"wrote {path}")
