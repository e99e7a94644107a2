"""Scenario configuration: every parameter of a run, with the paper's Table I as defaults.

A scenario is a tree of dataclasses loaded with Drake's ``yaml_load_typed`` and dumped with
``yaml_dump_typed`` (the pattern of Drake's ``examples/hardware_sim``). Numeric fields carry
their unit and valid range in ``field(metadata=...)``; :func:`validate` checks them, and
:func:`load_scenario` checks the raw YAML against the schema first so that an unknown key or a
wrong type is reported with its full dotted path (``haptic.k_x``), which Drake's loader does not.

Table I of the paper: k_x = k_y = 1000 N/m, k_z,max = 50 N/m, D = diag(10, 10, 50) N·s/m,
v_drill = 0.001 m/s, T = 2 s, k_scale = 3, alpha0 = 0.1, alpha1 = 0.9.
"""


import dataclasses as dc
import difflib
import math
import types
import typing
from pathlib import Path
from typing import Any

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from ortho_drake.config.resources import SCENARIOS, MissingFileError, find_file


class ScenarioError(ValueError):
    """A scenario value is invalid; the message names the field, the value and the rule."""


def _num(default: float, unit: str, *, lo: float | None = None, hi: float | None = None,
         lo_open: bool = False, hi_open: bool = False) -> Any:
    """A float field with its unit and valid interval (closed unless *_open)."""
    return dc.field(default=default, metadata=dict(unit=unit, lo=lo, hi=hi,
                                                   lo_open=lo_open, hi_open=hi_open))


def _vec(default: list[float], unit: str, *, n: int, lo: float | None = None,
         lo_open: bool = False) -> Any:
    """A fixed-length list-of-float field; every element must satisfy the bound."""
    return dc.field(default_factory=lambda: list(default),
                    metadata=dict(unit=unit, n=n, lo=lo, hi=None, lo_open=lo_open,
                                  hi_open=False))


@dc.dataclass
class HapticControllerConfig:
    """The shared interaction controller on the haptic device (paper Sec. III.C.2, Table I)."""

    # Lateral stiffness along task x, N/m (Table I: 1000).
    k_x: float = _num(1000.0, "N/m", lo=0.0)
    # Lateral stiffness along task y, N/m (Table I: 1000).
    k_y: float = _num(1000.0, "N/m", lo=0.0)
    # Axial stiffness at w = 1, N/m; K(w) uses w * k_z_max (Table I: 50).
    k_z_max: float = _num(50.0, "N/m", lo=0.0, lo_open=True)
    # Virtual damping diag(D_x, D_y, D_z), N*s/m (Table I: diag(10, 10, 50)).
    D: list[float] = _vec([10.0, 10.0, 50.0], "N*s/m", n=3, lo=0.0, lo_open=True)
    # Handle speed down the drilling axis under full robot control, m/s (Table I: 0.001).
    v_drill: float = _num(0.001, "m/s", lo=0.0, lo_open=True)
    # c in f_fdbk = (1 - c*w) f_sensor; the paper uses 0.5.
    feedback_reduction: float = _num(0.5, "1", lo=0.0, hi=1.0)
    # g in the additional drilling force f_add,z = -g*w*f_fdbk,z (docs/drilling_force.md);
    # 1 makes the handle hold v_drill through bone at w = 1, 0 is the paper taken literally.
    drilling_force_gain: float = _num(1.0, "1", lo=0.0, hi=1.0)
    # Time constant of the first-order low-pass on f_sensor before it is fed back, s (0: none).
    # Bone thrust rises steeply with feed, so the unfiltered feedback loop through the robot's
    # servo lag limit-cycles (stick-slip); F/T signals are low-passed in practice anyway.
    feedback_filter_time: float = _num(0.05, "s", lo=0.0, hi=1.0)
    # Controller period, s (the paper's interaction controller runs at 1 kHz).
    period: float = _num(0.001, "s", lo=0.0, lo_open=True, hi=0.1)
    # With real devices, the handle's spring on all axes while the safe state holds it, N/m
    # (the omega.3's 12 N then yields 2.4 mm; its rated stiffness is 14.5 N/mm).
    hold_stiffness: float = _num(5000.0, "N/m", lo=0.0, lo_open=True)


@dc.dataclass
class AttentionConfig:
    """The gaze-based attention model and allocation weight (paper Sec. III.B, Table I)."""

    # Attention window length T, s (Table I: 2).
    T: float = _num(2.0, "s", lo=0.0, lo_open=True)
    # Attention level below which w = 0 (Table I: 0.1).
    alpha0: float = _num(0.1, "1", lo=0.0, hi=1.0)
    # Attention level above which w = 1 (Table I: 0.9).
    alpha1: float = _num(0.9, "1", lo=0.0, hi=1.0)
    # Time constant of the exponential moving average applied to alpha, s (0: none).
    ema_time: float = _num(0.3, "s", lo=0.0)


@dc.dataclass
class SegmenterConfig:
    """Online fixation/saccade segmentation with a two-component GMM (paper Sec. III.B.1)."""

    # Length of the history of gaze speeds the GMM is fitted on, s.
    history: float = _num(20.0, "s", lo=0.0, lo_open=True)
    # Interval between refits, s (the refit runs at the first sample after each multiple).
    refit_interval: float = _num(1.0, "s", lo=0.0, lo_open=True)
    # Fewest valid speed samples before the GMM is used (before: the fallback threshold).
    min_samples: int = 30
    # Speed threshold used before the GMM exists or when the history is one cluster, deg/s.
    fallback_threshold: float = _num(40.0, "deg/s", lo=0.0, lo_open=True)
    # The two components count as one cluster if their means are closer than this, deg/s.
    min_separation: float = _num(40.0, "deg/s", lo=0.0)
    # ... or if the smaller weight is below this.
    min_weight: float = _num(0.02, "1", lo=0.0, hi=0.5)
    # Longest gap between valid samples that still counts as continuous gaze (a blink), s:
    # the speed is taken across it and its time can count toward attention; longer gaps
    # (tracking lost) do neither.
    max_gap: float = _num(0.3, "s", lo=0.0, lo_open=True)
    # Rate at which the pipeline polls for new gaze samples, Hz (above the headset's rate);
    # its period is a whole number of milliseconds, at least 2 (events on the 1 ms grid).
    poll_rate: float = _num(250.0, "Hz", lo=0.0, lo_open=True, hi=500.0)
    # The speed of a sample is taken over the newest earlier valid sample at least this much
    # older, s (0: the previous sample; at 60-120 Hz one interval is mostly tracker noise:
    # README, "Fixations on other eyes"). 30 ms: one interval at 30 Hz, two at 60 and three at
    # 90 Hz, also at a rate a little above them (33 ms took three intervals, 48 ms, at 62.5 Hz:
    # kappa 0.55 against 0.61 on labelled recordings, docs/fixations.md).
    speed_window: float = _num(0.030, "s", lo=0.0, hi=0.2)
    # A sample whose speed window holds more than one sample interval (60 Hz and up) waits for
    # the next sample and is classified on the geometric mean of the two speeds (one sample
    # later; on labelled recordings at 60 and 90 Hz worth 0.02-0.05 in kappa; not at 30 Hz,
    # where the speed into the sample after a saccade is what marks it: docs/fixations.md).
    centred_speed: bool = True
    # A speed above this is a saccade whatever the GMM says, deg/s: fitted on a noisy history
    # its crossing can rise above real saccades' speeds (0.5 deg of noise at 30 Hz).
    saccade_speed: float = _num(60.0, "deg/s", lo=0.0, lo_open=True)
    # Event filters around the classifier (fixation_filters.py, after Olsen 2012), each off
    # at 0 (median: 1); they delay the decision (README). Longest tracking loss filled in by
    # interpolation, s (Olsen: 75 ms).
    gap_fill: float = _num(0.075, "s", lo=0.0)
    # Moving median of the gaze direction over this many samples, odd (Olsen: 3; off in
    # Tobii's defaults, on here: it is worth 0.1 in kappa at 0.3 deg noise).
    median_window: int = 3
    # Fixations at most merge_time apart, s, and merge_angle apart, deg, are merged (Olsen:
    # 75 ms, 0.5 deg; 1 deg here, as the headset's noise is a few tenths of a degree).
    merge_time: float = _num(0.075, "s", lo=0.0)
    merge_angle: float = _num(1.0, "deg", lo=0.0)
    # Fixations shorter than this are discarded (become saccade), s (Olsen: 60 ms).
    min_fixation: float = _num(0.06, "s", lo=0.0)


@dc.dataclass
class EyeTrackerConfig:
    """The HoloLens 2 eye tracker as the simulated gaze source produces it."""

    # Sample rate, Hz (30 standard; 60 or 90 with the extended eye-tracking API). Samples fall
    # on the 1 ms grid: the period is 1/rate rounded to whole milliseconds (30 Hz: 33 ms).
    rate: float = _num(30.0, "Hz", lo=0.0, lo_open=True, hi=500.0)
    # Accuracy: RMS angle between a fixation's mean gaze and the point looked at, deg.
    accuracy: float = _num(1.5, "deg", lo=0.0)
    # Precision: RMS sample-to-sample noise of the gaze direction, deg.
    precision: float = _num(0.15, "deg", lo=0.0)


@dc.dataclass
class GazeBehaviorConfig:
    """How the simulated surgeon looks (see surgeon_gaze.py for sources of the numbers)."""

    # Fixation durations: log-normal with this median, s, and log-standard deviation.
    fixation_median: float = _num(0.35, "s", lo=0.05, hi=2.0)
    fixation_log_sd: float = _num(0.35, "1", lo=0.0, hi=2.0)
    # Fixational jitter (drift, microsaccades) within a fixation, RMS deg.
    jitter: float = _num(0.1, "deg", lo=0.0)
    # Shares of on-task fixations on vertebra, drill, path.
    target_weights: list[float] = _vec([0.7, 0.15, 0.15], "1", n=3, lo=0.0)
    # Rate of off-task glances (table, device, wall) while attending, 1/s.
    offtask_glance_rate: float = _num(0.05, "1/s", lo=0.0)
    # Share of fixations on the display while distracted (1: fully disengaged).
    disengagement: float = _num(0.95, "1", lo=0.0, hi=1.0)
    # Blinks: rate, 1/s, and duration, s.
    blink_rate: float = _num(0.25, "1/s", lo=0.0)
    blink_duration: float = _num(0.15, "s", lo=0.0, lo_open=True, hi=1.0)
    # Head sway amplitude, m; share of a gaze shift to the display made by turning the head.
    head_sway: float = _num(0.004, "m", lo=0.0)
    head_turn_share: float = _num(0.5, "1", lo=0.0, hi=1.0)


@dc.dataclass
class MapConfig:
    """The affine map from the haptic task frame to the robot (paper eq. 3)."""

    # Scale of the AR vertebra model; handle motion is divided by it (Table I: 3).
    k_scale: float = _num(3.0, "1", lo=0.0, lo_open=True)


@dc.dataclass
class RobotConfig:
    """The UR5 side: plant, emulated speedj velocity tracking, and the Cartesian servo."""

    # Step of the discrete MultibodyPlant, s.
    time_step: float = _num(0.001, "s", lo=0.0, lo_open=True, hi=0.01)
    # Period of the Cartesian servo (eq. 4), s (CB3 streams speedj at 125 Hz = 8 ms).
    servo_period: float = _num(0.008, "s", lo=0.0, lo_open=True, hi=0.1)
    # Proportional gain of the position error, 1/s.
    kp_position: float = _num(10.0, "1/s", lo=0.0, lo_open=True)
    # Proportional gain of the orientation error, 1/s.
    kp_orientation: float = _num(10.0, "1/s", lo=0.0, lo_open=True)
    # Damped pseudoinverse: smallest singular value below which damping starts.
    singular_threshold: float = _num(0.04, "1", lo=0.0, lo_open=True)
    # Damped pseudoinverse: damping at a singularity (lambda_max).
    max_damping: float = _num(0.04, "1", lo=0.0)
    # Joint speed limit the servo enforces, rad/s (UR5 hardware: 3.14).
    joint_velocity_limit: float = _num(1.0, "rad/s", lo=0.0, lo_open=True, hi=3.14)
    # speedj acceleration: the joint velocity moves toward the command at most this fast, rad/s^2.
    speedj_acceleration: float = _num(4.0, "rad/s^2", lo=0.0, lo_open=True)
    # Emulated speedj tracking: closed-loop pole of each joint's PID loop, rad/s.
    tracking_bandwidth: float = _num(120.0, "rad/s", lo=0.0, lo_open=True, hi=300.0)
    # Nominal elbow-up configuration that seeds the initial inverse kinematics, rad.
    q_nominal: list[float] = dc.field(
        default_factory=lambda: [0.3, -1.9, -1.6, -1.2, 1.57, 0.0])


@dc.dataclass
class BoneLayer:
    """One layer along the planned path, from the entry point inward."""

    # Name used in logs (e.g. "cortical", "cancellous").
    name: str = "cancellous"
    # Thickness along the path, m.
    thickness: float = _num(0.03, "m", lo=0.0, lo_open=True)
    # Apparent density, g/cm^3.
    density: float = _num(0.24, "g/cm^3", lo=0.0, lo_open=True)


def _synthetic_bone() -> list[BoneLayer]:
    # Synthetic vertebra as used in the paper's study: a 30 pcf (0.48 g/cm^3) polyurethane
    # shell around 15 pcf (0.24 g/cm^3) cancellous foam (ASTM F1839 grades); lumbar pedicle
    # cortex is 0.6-1.6 mm and pedicle trajectories 37-40 mm long.
    return [BoneLayer("cortical", 0.0015, 0.48), BoneLayer("cancellous", 0.035, 0.24),
            BoneLayer("far_cortical", 0.0015, 0.48)]


@dc.dataclass
class PatientConfig:
    """The vertebra, the planned pilot hole and the drill-bone interaction."""

    # Vertebra frame V in the robot base W: position, m, and roll-pitch-yaw, rad (default:
    # the phantom lying prone, anterior (+y of V) down, rotated 0.35 rad about the vertical).
    p_WV: list[float] = _vec([0.43776, 0.12648, 0.00831], "m", n=3)
    rpy_WV: list[float] = _vec([-1.5707963, 0.0, 0.35], "rad", n=3)
    # Planned entry point in V, m, and direction into the bone in V (normalised on use);
    # default: the phantom's left pedicle axis from where it leaves the bone posteriorly
    # (phantom.default_plan, to 1 um).
    p_VE: list[float] = _vec([-0.018911, -0.041694, 0.0], "m", n=3)
    d_V: list[float] = _vec([0.207912, 0.978148, 0.0], "1", n=3)
    # Without a CT (ct: ""), the bone along the path from the entry point (default: the
    # synthetic bone of the paper's study).
    layers: list[BoneLayer] = dc.field(default_factory=_synthetic_bone)
    # Thrust power law F = C * f^a * rho^b (f feed in mm/s, rho in g/cm^3; Jacobs 1976 form).
    thrust_C: float = _num(36.0, "N", lo=0.0)
    thrust_a: float = _num(0.6, "1", lo=0.0, lo_open=True, hi=1.0)
    thrust_b: float = _num(1.0, "1", lo=0.0)
    # Below this feed the law is linear (the power law's slope is infinite at 0), mm/s.
    thrust_f0: float = _num(0.05, "mm/s", lo=0.0, lo_open=True)
    # Contact between the bit and the uncut bone at the cutting front: stiffness, N/m, and
    # damping, N*s/m (the bone is a wall that yields only by being cut).
    contact_stiffness: float = _num(1.0e5, "N/m", lo=0.0, lo_open=True)
    contact_damping: float = _num(500.0, "N*s/m", lo=0.0)
    # Lateral stiffness of the bone around the bit, N/m, and its tilt stiffness, N*m/rad.
    lateral_stiffness: float = _num(5000.0, "N/m", lo=0.0)
    tilt_stiffness: float = _num(1.0, "N*m/rad", lo=0.0)
    # Depth over which the lateral support builds up after entry, m.
    engage_depth: float = _num(0.005, "m", lo=0.0, lo_open=True)
    # The patient's CT: "phantom" (the built-in lumbar vertebra, ortho_drake/patient/phantom.py), a
    # NIfTI file (.nii, .nii.gz) or a folder of one DICOM series, or "" for none (the layers
    # above and a stylised vertebra). With a CT, p_VE and d_V are in the CT's frame (m, axes
    # ``frame``), the drill-bone force follows its density along the plan, and the AR scene
    # and Meshcat show its bone surface. A relative path in a scenario file is the file's
    # beside it, if there is one.
    ct: str = "phantom"
    # Voxels at or above this are bone (the mask, the surface, the plan check), HU.
    bone_threshold: float = 150.0
    # HU -> apparent density: rho = density_slope * HU + density_intercept (g/cm^3, >= 0).
    density_slope: float = _num(1e-3, "g/cm^3/HU", lo=0.0, lo_open=True)
    density_intercept: float = 0.0
    # Radius of the pilot drill, m (the plan check's clearance, the density around the tip).
    drill_radius: float = _num(1.25e-3, "m", lo=0.0, lo_open=True)
    # Paired fiducials, in V (the CT) and measured in W, m: if given (3 or more, not on one
    # line), X_WV is their least-squares rigid fit and p_WV, rpy_WV are not used.
    fiducials_V: list[list[float]] = dc.field(default_factory=list)
    fiducials_W: list[list[float]] = dc.field(default_factory=list)
    # The axes p_VE, d_V and fiducials_V are written in: "RAS" (V itself: +x the patient's
    # right, +y anterior, +z superior; NIfTI's) or "LPS" (DICOM's patient axes, which most
    # DICOM viewers show: x and y the other way).
    frame: str = "RAS"

    def to_V(self, points) -> list:
        """Points or directions (3, or N x 3) written in ``frame``, in V (RAS)."""
        flip = (-1.0, -1.0, 1.0) if self.frame == "LPS" else (1.0, 1.0, 1.0)
        if points and isinstance(points[0], (list, tuple)):
            return [[f * float(v) for f, v in zip(flip, p, strict=True)] for p in points]
        return [f * float(v) for f, v in zip(flip, points, strict=True)]


@dc.dataclass
class FtSensorConfig:
    """The ATI Mini40 F/T sensor (SI-80-4 calibration)."""

    # Standard deviation of the force noise per axis, N, and of the torque noise, N*m.
    force_noise: float = _num(0.02, "N", lo=0.0)
    torque_noise: float = _num(0.0005, "N*m", lo=0.0)
    # Sensing ranges: Fx, Fy, Fz, N, and torque, N*m (SI-80-4: 80, 80, 240 N; 4 N*m).
    force_range: list[float] = _vec([80.0, 80.0, 240.0], "N", n=3, lo=0.0, lo_open=True)
    torque_range: float = _num(4.0, "N*m", lo=0.0, lo_open=True)
    # Sample period, s.
    period: float = _num(0.001, "s", lo=0.0, lo_open=True)
    # What the unloaded transducer reads (fx fy fz N, tx ty tz N*m): a real one's is never
    # zero, and drifts with temperature (ortho-drake ft-calibrate identifies it).
    offset: list[float] = _vec([0.0] * 6, "N, N*m", n=6)


@dc.dataclass
class ToolConfig:
    """The tool on the F/T sensor as the controller compensates it
    (systems/controller/ft_to_task_force.py): the sensor's offset, the tool's weight and the
    sensor's mounting. The defaults are the shipped model's (models/ur5.py), unrotated, with no
    offset."""

    # The tool's (drill and bit) mass, kg, and centre of mass in the sensor frame S, m.
    mass: float = _num(0.6, "kg", lo=0.0, hi=20.0)
    com_S: list[float] = _vec([0.0, 0.0, 0.075], "m", n=3)
    # The sensor's unloaded reading (fx fy fz N, tx ty tz N*m), subtracted from every reading.
    offset_S: list[float] = _vec([0.0] * 6, "N, N*m", n=6)
    # The sensor's mounting: roll-pitch-yaw of its frame S in the flange frame tool0, rad
    # (the simulated sensor is mounted the same way).
    rpy_FS: list[float] = _vec([0.0, 0.0, 0.0], "rad", n=3)
    # A calibration file written by `ortho-drake ft-calibrate` (its mass, com_S and offset_S
    # replace the three above); relative paths are the working folder's. Empty: none.
    calibration: str = ""


@dc.dataclass
class SceneConfig:
    """Where things are in the room R (the headset's world: floor origin, +z up, +y away from
    the seated surgeon). The AR scene is registered to the haptic device's task frame."""

    # Haptic device base H in R: position, m, and roll-pitch-yaw, rad (H has +z down).
    p_RH: list[float] = _vec([0.0, 0.05, 1.25], "m", n=3)
    rpy_RH: list[float] = _vec([math.pi, 0.0, 0.0], "rad", n=3)
    # External display (distraction task) centre and orientation in R.
    p_RD: list[float] = _vec([0.75, 0.45, 1.30], "m", n=3)
    rpy_RD: list[float] = _vec([0.0, 0.0, -0.6], "rad", n=3)
    # Nominal eye position (between the eyes) in R, m, and the head's rest orientation, rad.
    p_R_eye: list[float] = _vec([0.0, -0.50, 1.45], "m", n=3)
    rpy_R_head: list[float] = _vec([0.0, 0.0, 0.0], "rad", n=3)
    # Subdivisions of the room's spatial mesh (each multiplies its triangles by 4).
    mesh_subdivisions: int = 4


@dc.dataclass
class DeviceConfig:
    """The simulated Force Dimension omega.3: a 3-DOF rotary delta (see haptic_plant.py).

    Linkage lengths are the published Novint Falcon delta (libnifalcon, after Stamper) scaled by
    ``geometry_scale``; 1.6 gives the omega.3's ~160 mm x 110 mm cylindrical workspace.
    """

    # Factor applied to the template lengths below.
    geometry_scale: float = _num(1.6, "1", lo=0.0, lo_open=True)
    # Template upper-arm (actuated link) length a, m (Falcon: 0.060).
    upper_arm: float = _num(0.060, "m", lo=0.0, lo_open=True)
    # Template parallelogram (forearm) length b, m (Falcon: 0.1025).
    parallelogram: float = _num(0.1025, "m", lo=0.0, lo_open=True)
    # Template base-radius minus effector-radius e = R - r, m.
    radius_offset: float = _num(0.025, "m", lo=0.0)
    # Origin of the haptic task frame (entry point) in the device base H, m; H has +z down.
    p_HTo: list[float] = _vec([0.0, 0.0, 0.095], "m", n=3)
    # Mass of one upper arm, kg, uniform rod about the motor axis.
    arm_mass: float = _num(0.08, "kg", lo=0.0)
    # Mass of one parallelogram, kg, lumped half at the elbow and half at the effector.
    parallelogram_mass: float = _num(0.03, "kg", lo=0.0)
    # Mass of the effector platform with the handle, kg.
    effector_mass: float = _num(0.15, "kg", lo=0.0, lo_open=True)
    # Rotor inertia of each motor with its capstan reduction, reflected to the joint, kg*m^2.
    motor_inertia: float = _num(2e-5, "kg*m^2", lo=0.0)
    # Viscous friction at each joint, N*m*s/rad.
    joint_damping: float = _num(1e-4, "N*m*s/rad", lo=0.0)
    # Lower and upper joint limits, rad (0 = upper arm horizontal, + = arm down).
    joint_lower: float = _num(math.radians(-50.0), "rad", lo=-math.pi / 2)
    joint_upper: float = _num(math.radians(90.0), "rad", hi=math.pi)
    # Stiffness and damping of the joint-limit stops (unilateral), N*m/rad and N*m*s/rad.
    limit_stiffness: float = _num(50.0, "N*m/rad", lo=0.0)
    limit_damping: float = _num(0.5, "N*m*s/rad", lo=0.0)
    # Ceiling on the commanded handle force, N (omega.3: 12 N continuous).
    max_force: float = _num(12.0, "N", lo=0.0, lo_open=True)
    # Step of the device model (semi-implicit Euler), s; the omega.3 servo loop runs at 1 kHz.
    time_step: float = _num(0.001, "s", lo=0.0, lo_open=True, hi=0.002)
    # Gravitational acceleration along +z of H (down), m/s^2.
    gravity: float = _num(9.81, "m/s^2", lo=0.0)
    # Whether the device adds g(theta) to the command, as the SDK does.
    gravity_compensation: bool = True


@dc.dataclass
class HandConfig:
    """The simulated participant's hand on the handle (see surgeon_hand.py)."""

    # Whether a simulated hand holds the handle (false: nobody touches it).
    present: bool = True
    # Grip stiffness between the hand and the handle, N/m.
    grip_stiffness: float = _num(300.0, "N/m", lo=0.0, lo_open=True)
    # Damping of the relaxed hand and arm, N*s/m.
    grip_damping: float = _num(0.5, "N*s/m", lo=0.0)
    # Time constant with which the relaxed arm follows the handle, s (passive compliance);
    # grip_stiffness * grip_follow_time is the passive hand's drag per m/s.
    grip_follow_time: float = _num(0.01, "s", lo=0.0, lo_open=True)
    # Preferred handle feed speed along the drilling axis while pushing, m/s.
    preferred_speed: float = _num(0.0015, "m/s", lo=0.0, lo_open=True)
    # Rate at which the push force grows per unit of speed shortfall, N/s per m/s = N/m.
    push_gain: float = _num(3000.0, "N/m", lo=0.0, lo_open=True)
    # Delay between a change the participant sees (attention, depth) and the hand's reaction, s.
    reaction_delay: float = _num(0.15, "s", lo=0.0, hi=1.0)
    # Largest push force along the axis, N.
    force_limit: float = _num(10.0, "N", lo=0.0, lo_open=True)
    # Time the push takes to fade from force_limit to zero when not attending or done, s.
    fade_time: float = _num(0.2, "s", lo=0.0, lo_open=True)
    # RMS of the physiological tremor force per axis, N; 0 disables it.
    tremor_rms: float = _num(0.05, "N", lo=0.0)
    # Tremor band, Hz (physiological tremor: 8-12 Hz).
    tremor_band: list[float] = _vec([8.0, 12.0], "Hz", n=2, lo=0.0, lo_open=True)
    # Period of the hand model, s (200 Hz: well above the 8-12 Hz tremor and the hand's
    # own bandwidth; the grip force itself follows the handle at every device step).
    period: float = _num(0.005, "s", lo=0.0, lo_open=True, hi=0.1)


@dc.dataclass
class ProtocolConfig:
    """The drilling task (paper Sec. IV.A)."""

    # Depth of the pilot hole, m (paper: 0.03).
    target_depth: float = _num(0.03, "m", lo=0.0, lo_open=True)
    # The hole counts as finished within this distance of target_depth, m.
    completion_tolerance: float = _num(1e-4, "m", lo=0.0, lo_open=True)
    # Longest simulated time of one run, s.
    duration: float = _num(120.0, "s", lo=0.0, lo_open=True)
    # What starts the distraction phase: "depth" (the drill reaches distraction_depth) or
    # "time" (at distraction_start).
    distraction_onset: str = "depth"
    # Drill depth that starts the distraction when distraction_onset = "depth", m (mid-hole).
    distraction_depth: float = _num(0.015, "m", lo=0.0)
    # Start of the distraction phase when distraction_onset = "time", s.
    distraction_start: float = _num(30.0, "s", lo=0.0)
    # Length of the distraction phase, s (paper: 20); 0 disables it.
    distraction_duration: float = _num(20.0, "s", lo=0.0)


@dc.dataclass
class Spread:
    """A participant parameter: normal(mean, sd) truncated to [lo, hi] (sd 0: always mean)."""

    mean: float = 0.0
    sd: float = 0.0
    lo: float = dc.field(default=-math.inf, metadata=dict(infinite_ok=True))
    hi: float = dc.field(default=math.inf, metadata=dict(infinite_ok=True))


@dc.dataclass
class PopulationConfig:
    """Virtual participants: how they differ (see ortho_drake/study/population.py for the
    sources)."""

    # Preferred handle feed speed, m/s (drill feed = / k_scale).
    preferred_speed: Spread = dc.field(default_factory=lambda: Spread(0.0015, 0.0004, 0.0006,
                                                                      0.003))
    # Grip stiffness, N/m.
    grip_stiffness: Spread = dc.field(default_factory=lambda: Spread(300.0, 80.0, 120.0, 600.0))
    # Visual reaction delay, s.
    reaction_delay: Spread = dc.field(default_factory=lambda: Spread(0.2, 0.04, 0.12, 0.35))
    # Push force limit, N.
    force_limit: Spread = dc.field(default_factory=lambda: Spread(10.0, 1.5, 6.0, 12.0))
    # Tremor force RMS per axis, N.
    tremor_rms: Spread = dc.field(default_factory=lambda: Spread(0.05, 0.015, 0.01, 0.12))
    # Median fixation duration, s.
    fixation_median: Spread = dc.field(default_factory=lambda: Spread(0.35, 0.06, 0.2, 0.6))
    # Off-task glances while attending, 1/s.
    offtask_glance_rate: Spread = dc.field(default_factory=lambda: Spread(0.05, 0.03, 0.0,
                                                                          0.2))
    # Share of distraction-phase fixations on the display.
    disengagement: Spread = dc.field(default_factory=lambda: Spread(0.92, 0.05, 0.75, 1.0))


@dc.dataclass
class DemoConfig:
    """The haptic-only demo (before the robot side exists): w schedule and stand-in bone force."""

    # Breakpoint times of the piecewise-constant w schedule, s (used when setting = "schedule").
    w_times: list[float] = dc.field(default_factory=lambda: [0.0, 20.0, 40.0])
    # w on each interval starting at the matching time.
    w_values: list[float] = dc.field(default_factory=lambda: [1.0, 0.0, 1.0])
    # Magnitude of the stand-in thrust that resists the handle moving down past the entry, N.
    thrust: float = _num(3.0, "N", lo=0.0)
    # Simulated time of the demo, s.
    duration: float = _num(60.0, "s", lo=0.0, lo_open=True)


@dc.dataclass
class SafetyConfig:
    """The safety supervisor's limits (systems/controller/safety.py): what it enforces whatever the
    hand, w or the devices do."""

    # Period of the supervisor's rules, s: a whole number of milliseconds (events on the 1 ms
    # grid); its gates act on every 1 ms sample whatever this is.
    period: float = _num(0.002, "s", lo=0.0, lo_open=True, hi=0.05)
    # The drill never passes protocol.target_depth + depth_margin, m: the robot's target is
    # capped there and the handle meets a wall at the matching handle depth.
    depth_margin: float = _num(0.001, "m", lo=0.0, lo_open=True, hi=0.01)
    # The drill's target may lead the measured drill depth by at most this, m: the servo
    # feeds at kp_position times the lead (0.6 mm: 6 mm/s), which bounds the thrust the
    # robot can drive into bone. (A hand drilling cortex leads by up to 0.48 mm as the bit
    # bites and slips; the default study never meets the cap.)
    feed_lead: float = _num(6e-4, "m", lo=0.0, lo_open=True)
    # Stiffness of the handle's wall at the depth limit (and at a stopped feed), N/m (the
    # omega.3's 12 N then presses 2.4 mm into it at the default 5000 N/m).
    wall_stiffness: float = _num(5000.0, "N/m", lo=0.0, lo_open=True)
    # After a reset ends the safe state, the handle's hold hands over to the controller's
    # command over this time, s (a hand that pushed against the hold does not lunge).
    release_time: float = _num(0.5, "s", lo=0.0, lo_open=True, hi=10.0)
    # The drill tip farther than this from the planned axis stops the feed, m.
    lateral_limit: float = _num(0.0015, "m", lo=0.0, lo_open=True)
    # Thrust (the sensed axial force, low-passed by thrust_filter_time) above this stops the
    # feed, N (a quarter of the Mini40's 240 N range; the robot's feed through human cortex,
    # the shipped human_lumbar scenario, needs 33 N).
    thrust_limit: float = _num(60.0, "N", lo=0.0, lo_open=True)
    # Time constant of the thrust low-pass the force rules read, s (a 1 ms spike of 100 N
    # moves it 10 N at 10 ms).
    thrust_filter_time: float = _num(0.01, "s", lo=0.0, lo_open=True, hi=0.5)
    # Breakthrough (after Ong & Bouazza-Marouf 1999, systems/controller/safety.py): the thrust's
    # recent peak was above breakthrough_min_thrust, it has fallen below breakthrough_drop of it and
    # below breakthrough_residual, and the tip is breakthrough_advance deeper than where the
    # thrust last stood above breakthrough_min_thrust.
    breakthrough_min_thrust: float = _num(2.0, "N", lo=0.0, lo_open=True)
    breakthrough_drop: float = _num(0.3, "1", lo=0.0, lo_open=True, hi=1.0, hi_open=True)
    breakthrough_residual: float = _num(1.0, "N", lo=0.0, lo_open=True)
    breakthrough_advance: float = _num(2e-4, "m", lo=0.0, lo_open=True)
    # Time over which the recent thrust peak decays, s.
    peak_memory: float = _num(1.0, "s", lo=0.0, lo_open=True)
    # Joint position limits the servo's command respects, rad (default: the UR5's +-2 pi);
    # a joint is slowed so it would reach its limit no sooner than joint_stop_time.
    joint_lower: list[float] = _vec([-2 * math.pi] * 6, "rad", n=6)
    joint_upper: list[float] = _vec([2 * math.pi] * 6, "rad", n=6)
    joint_stop_time: float = _num(0.1, "s", lo=0.0, lo_open=True)
    # Largest drill-tip speed the servo commands, m/s (the whole command is scaled down).
    # (10 mm/s: thirty times the robot's drilling feed, a fifth of a hand's quick motion.)
    tool_speed_limit: float = _num(0.01, "m/s", lo=0.0, lo_open=True)


FAULT_KINDS = ("gaze_dropout", "gaze_loss", "gaze_noise", "gaze_bias", "ft_spike", "ft_drift",
               "ft_dropout", "ft_nan", "command_delay", "command_drop", "hand_spike",
               "hand_release", "far_cortex")


@dc.dataclass
class FaultConfig:
    """One injected fault (ortho_drake/builders/faults.py): what, from when, for how long, how
    big."""

    # One of FAULT_KINDS.
    kind: str = "ft_spike"
    # Start, s (for far_cortex, unused).
    start: float = _num(10.0, "s", lo=0.0)
    # Length, s.
    duration: float = _num(1.0, "s", lo=0.0, lo_open=True)
    # Size, in the kind's unit: gaze_noise deg RMS, gaze_bias deg, ft_spike N (sensor z),
    # ft_drift N/s, command_delay s, hand_spike N (down the axis), far_cortex m (depth at
    # which the far cortex ends); unused by the dropouts, losses and the release.
    size: float = _num(0.0, "(kind)", lo=-1e3, hi=1e3)
    # Repeat period of ft_spike and hand_spike within the window, s (each lasts one 1 ms
    # sample, or hand_spike 50 ms).
    period: float = _num(1.0, "s", lo=0.002)


@dc.dataclass
class Ur5Stream:
    """How the safety supervisor watches the arm's status stream, simulated or real (an
    injected fault can age a simulated one: builders/faults.py)."""

    # A status older than this is stale, s (the ur5.status_age port says how old it is).
    status_timeout: float = _num(0.05, "s", lo=0.0, lo_open=True)
    # Wall time to wait for the first status when a run starts, s (0: do not wait).
    startup_timeout: float = _num(5.0, "s", lo=0.0)
    # The arm not following a non-zero commanded velocity for longer than this is a fault, s
    # (hardware/ur5_lcm.py: a protective stop, a stopped program, commands the driver skips).
    ack_timeout: float = _num(0.1, "s", lo=0.0, lo_open=True)


@dc.dataclass
class SimUr5(Ur5Stream):
    """The simulated UR5, the bone it drills and the Mini40 on its wrist (``hardware.ur5``'s
    default: the world of ``robot``, ``patient`` and ``ft_sensor``)."""


@dc.dataclass
class LcmUr5Driver(Ur5Stream):
    """The real UR5 through drake-ur-driver's LCM messages (``lcmt_ur_status`` in,
    ``lcmt_ur_command`` out; hardware/ur5_lcm.py). Written ``ur5: !LcmUr5Driver {...}``."""

    # LCM URL; the default multicast group with ttl=0 never leaves the machine.
    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    status_channel: str = "UR_ROBOT_STATUS"
    command_channel: str = "UR_ROBOT_COMMAND"
    # Period of the velocity (speedj) commands, s: the CB3 takes 125 Hz.
    command_period: float = _num(0.008, "s", lo=0.0, lo_open=True)
    # drake-ur-driver's --expire_sec: it drops a command whose utime is further than this from
    # its own clock, s. The start-up check refuses to run when our clocks differ by half of it.
    expire_sec: float = _num(0.1, "s", lo=0.0, lo_open=True, hi=4294.0)
    # drake-ur-driver's --command_stop_limit: after this many 8 ms cycles without a valid
    # command it stops the arm (stopj).
    command_stop_limit: int = 5
    # The start-up check (hardware/ur5_link.py) turns the last joint (which spins the drill
    # about its own axis) at this speed for a few command periods and back, rad/s, to see
    # that the driver executes what it is sent.
    probe_speed: float = _num(0.01, "rad/s", lo=0.0, lo_open=True, hi=0.1)
    # A hardware trial starts only with every joint within this of q0, rad (ortho-drake home).
    home_tolerance: float = _num(0.002, "rad", lo=0.0, lo_open=True, hi=0.1)
    # Joint speed of ortho-drake home and of the F/T calibration's moves, rad/s.
    home_speed: float = _num(0.1, "rad/s", lo=0.0, lo_open=True, hi=0.5)


UR_CONTROL_MODES = ("status_only", "velocity", "position", "tcp_pose", "tcp_velocity")


@dc.dataclass
class EmulatorConfig:
    """The stand-in for drake-ur-driver and the arm behind it that ``ortho-drake emulate`` runs
    (hardware/ur5_emulator.py), with drake-ur-driver's flags and the failures a test switches
    on. The driver's expire_sec and command_stop_limit are ``hardware.ur5``'s."""

    # drake-ur-driver's --control_mode: the commands it takes (one of UR_CONTROL_MODES; this
    # project sends velocity; the real driver's default is position).
    control_mode: str = "velocity"
    # Period of lcmt_ur_status, s (the CB3's RTDE runs at 125 Hz).
    status_period: float = _num(0.008, "s", lo=0.0, lo_open=True, hi=0.1)
    # A protective stop (status goes on, robot_mode running, target_qd and the arm at zero)
    # from this time of the emulator's run for this long, s (duration 0: none).
    protective_stop_start: float = _num(0.0, "s", lo=0.0)
    protective_stop_duration: float = _num(0.0, "s", lo=0.0)
    # Every command skipped (as the driver skips expired ones) from this time for this long, s.
    skip_commands_start: float = _num(0.0, "s", lo=0.0)
    skip_commands_duration: float = _num(0.0, "s", lo=0.0)
    # Each status reaches the network this late after it was stamped, s.
    status_lag: float = _num(0.0, "s", lo=0.0, hi=10.0)
    # The emulated driver's PC clock runs this far ahead of ours, s.
    clock_offset: float = _num(0.0, "s", lo=-1e9, hi=1e9)
    # The emulated arm starts this far from q0, per joint, rad (as a real arm is wherever it
    # was left: ortho-drake home brings it to q0).
    start_offset: list[float] = _vec([0.0] * 6, "rad", n=6)


@dc.dataclass
class FtStream:
    """How the safety supervisor watches the F/T readings, simulated or real."""

    # A reading older than this is stale, s (ft.status says how old it is): 50 records at
    # 1 kHz, long enough for a loaded PC's hiccups, short against the drill's ~0.3 mm/s feed.
    timeout: float = _num(0.05, "s", lo=0.0, lo_open=True)


@dc.dataclass
class SimFt(FtStream):
    """The simulated Mini40 (``ft_sensor``), ``hardware.ft``'s default; with ``SimUr5`` only."""


@dc.dataclass
class NetFtDriver(FtStream):
    """The real Mini40 through its ATI Net F/T box's RDT stream over UDP
    (hardware/netft_rdt.py); with ``LcmUr5Driver`` only. Written ``ft: !NetFtDriver {...}``."""

    # The Net F/T box's address and RDT port.
    address: str = "192.168.1.1"
    port: int = 49152
    # The box's calibration: counts per N and per N*m (its web page / calibration file).
    counts_per_force: float = _num(1.0e6, "counts/N", lo=0.0, lo_open=True)
    counts_per_torque: float = _num(1.0e6, "counts/(N*m)", lo=0.0, lo_open=True)
    # Send the box's software-bias command before streaming (it then reports the change from
    # the load at start, the tool's weight included: the controller's gravity compensation
    # assumes an unbiased sensor, so leave this off unless that is accounted for).
    bias_at_start: bool = False


@dc.dataclass
class SimOmega:
    """The simulated omega.3 (the delta model of ``device``), ``hardware.omega``'s default."""


@dc.dataclass
class OmegaSdkDriver:
    """The real omega.3 through the Force Dimension SDK (the ``forcedimension-core`` bindings,
    extra ``hardware``; hardware/omega_sdk.py). Written ``omega: !OmegaSdkDriver {}``."""

    # The device's own frame D in the haptic base frame H (whose +z points down the drilling
    # axis): the omega.3 reports x toward the user, z up, so D is H turned half about x.
    rpy_HD: list[float] = _vec([math.pi, 0.0, 0.0], "rad", n=3)


@dc.dataclass
class GazeStream:
    """How the safety supervisor watches the gaze samples (when w comes from them), simulated
    or real."""

    # A sample older than this is stale, s (gaze.status says how old): 6 samples at 30 Hz.
    timeout: float = _num(0.2, "s", lo=0.0, lo_open=True)


@dc.dataclass
class SimGaze(GazeStream):
    """The simulated headset measuring the participant's eyes (``eye_tracker``), or the
    recording ``gaze_replay`` names: ``hardware.gaze``'s default."""


@dc.dataclass
class LcmGazeDriver(GazeStream):
    """The real headset's samples as ``lcmt_gaze_sample`` messages over LCM
    (hardware/gaze_lcm.py). Written ``gaze: !LcmGazeDriver {...}``."""

    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    channel: str = "GAZE_SAMPLE"


@dc.dataclass
class Hl2ssGazeDriver(GazeStream):
    """The HoloLens 2's own eye tracker through hl2ss's extended eye tracking stream (the hl2ss
    server app or Unity plugin on the headset; hardware/hl2ss_eet.py). Written
    ``gaze: !Hl2ssGazeDriver {host: ...}``."""

    # The headset's address, its EET and remote-configuration ports (hl2ss's defaults).
    host: str = ""
    eet_port: int = 3817
    rc_port: int = 3809
    # Frame rate asked of the tracker, Hz: 30, 60 or 90 (older OS builds cap 90 at 60).
    rate: int = 30
    # Connecting, and a stream with no packet for this long (it sends one at least every 9
    # frame periods), is given up and connected again, s.
    connect_timeout: float = _num(2.0, "s", lo=0.0, lo_open=True)
    read_timeout: float = _num(1.0, "s", lo=0.0, lo_open=True)
    # With the combined gaze invalid, use one eye's (the left, else the right) when valid.
    eye_fallback: bool = True
    # The hl2ss world A (origin where the headset app started, +y up, forward -z) in the room
    # R: position, m, and roll-pitch-yaw, rad (default: the same origin, +y up turned to +z).
    # (``ortho-drake register-headset`` measures it.)
    p_RA: list[float] = _vec([0.0, 0.0, 0.0], "m", n=3)
    rpy_RA: list[float] = _vec([1.5707963267948966, 0.0, 0.0], "rad", n=3)
    # The AR overlay (drill, planned path, target, depth read-out) drawn by the headset's Unity
    # app through hl2ss's Remote Unity Scene on rus_port (needs the hl2ss Unity plugin and its
    # RemoteUnityScene script), updated overlay_rate times a second (at most 30).
    ar_overlay: bool = False
    rus_port: int = 3816
    overlay_rate: float = _num(30.0, "Hz", lo=0.0, hi=30.0, lo_open=True)
    # hl2ss's spatial input stream (the hands), which ``ortho-drake register-headset`` reads.
    si_port: int = 3812


@dc.dataclass
class OperatorConfig:
    """The operator's console of a run with real devices: ``lcmt_operator_command`` messages
    (``ortho-drake reset`` sends one) on ``channel`` over ``lcm_url``."""

    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0"
    channel: str = "OPERATOR_COMMAND"


@dc.dataclass
class HardwareConfig:
    """Which devices are real: each device is its simulated config (the default) or a
    driver's, chosen by a YAML tag (``ur5: !LcmUr5Driver {...}``), as Drake's hardware_sim
    chooses its drivers. The arm, the bone and the F/T sensor are one world: ``ur5`` and ``ft``
    are both simulated or both real. The headset and the omega.3 can each be real with the
    rest simulated."""

    ur5: SimUr5 | LcmUr5Driver = dc.field(default_factory=SimUr5)
    ft: SimFt | NetFtDriver = dc.field(default_factory=SimFt)
    gaze: SimGaze | LcmGazeDriver | Hl2ssGazeDriver = dc.field(default_factory=SimGaze)
    omega: SimOmega | OmegaSdkDriver = dc.field(default_factory=SimOmega)
    operator: OperatorConfig = dc.field(default_factory=OperatorConfig)
    # The SCHED_FIFO priority of the loop's thread in a run paced at real time (1-99; 0: the
    # ordinary scheduler). Needs CAP_SYS_NICE or an rtprio limit (framework/realtime_scheduling.py):
    # without it the run refuses to start.
    realtime_priority: int = _num(0, "SCHED_FIFO priority", lo=0, hi=99)

    def any_real(self) -> bool:
        """Whether any device is real (then the run is paced at real time and watched)."""
        return not all(is_simulated(d) for d in (self.ur5, self.gaze, self.omega))


SIMULATED_DEVICES = (SimUr5, SimFt, SimGaze, SimOmega)


def is_simulated(device: Any) -> bool:
    """Whether a ``hardware`` device config is the simulated one (not a driver's)."""
    return isinstance(device, SIMULATED_DEVICES)


# The frame rates the HoloLens 2's extended eye tracker supports (hl2ss:
# extended_eye_tracking.cpp, SetTargetFrameRate accepts only SupportedTargetFrameRates).
HL2SS_RATES = (30, 60, 90)
# The URL schemes LCM has providers for (lcm's lcm.c: udpm, mpudpm, file, memq, tcpq).
LCM_PROVIDERS = ("udpm", "mpudpm", "memq", "file", "tcpq")
# The spelling before the drivers were tagged (``driver: lcm``), and each one's tag.
OLD_DRIVER_SPELLING = {("ur5", "lcm"): "LcmUr5Driver", ("ft", "netft"): "NetFtDriver",
                       ("gaze", "lcm"): "LcmGazeDriver", ("omega", "sdk"): "OmegaSdkDriver"}


SETTINGS = ("robot", "human", "shared", "schedule")


def _default_simulator() -> SimulatorConfig:
    # Fixed-step RK2 at the controller rate: deterministic, and accurate for the device's
    # slowest-to-fastest modes (the stiffest, the 1000 N/m lateral spring on ~0.3 kg, is ~9 Hz).
    return SimulatorConfig(integration_scheme="runge_kutta2", max_step_size=0.001,
                           use_error_control=False, target_realtime_rate=0.0)


@dc.dataclass
class Scenario:
    """Everything a run needs. Defaults are the paper's Table I and a default participant."""

    # Seed for every random element (tremor, sensor noise, gaze, ...): each draws its own
    # stream of it (framework/noise.py), so one seed reproduces a run.
    seed: int = 0
    # Who controls: "robot" (w = 1), "human" (w = 0), "shared" (w from gaze attention),
    # "schedule" (w from the demo.w_* breakpoints).
    setting: str = "robot"
    # Recorded gaze to replay in the shared setting (CSV, see systems/station/gaze_replay.py);
    # empty: the simulated surgeon's gaze.
    gaze_replay: str = ""
    # Sampling period of the logged signals written to the output folder, s.
    log_period: float = _num(0.01, "s", lo=0.0, lo_open=True)
    haptic: HapticControllerConfig = dc.field(default_factory=HapticControllerConfig)
    attention: AttentionConfig = dc.field(default_factory=AttentionConfig)
    segmenter: SegmenterConfig = dc.field(default_factory=SegmenterConfig)
    eye_tracker: EyeTrackerConfig = dc.field(default_factory=EyeTrackerConfig)
    gaze: GazeBehaviorConfig = dc.field(default_factory=GazeBehaviorConfig)
    map: MapConfig = dc.field(default_factory=MapConfig)
    robot: RobotConfig = dc.field(default_factory=RobotConfig)
    patient: PatientConfig = dc.field(default_factory=PatientConfig)
    ft_sensor: FtSensorConfig = dc.field(default_factory=FtSensorConfig)
    tool: ToolConfig = dc.field(default_factory=ToolConfig)
    scene: SceneConfig = dc.field(default_factory=SceneConfig)
    device: DeviceConfig = dc.field(default_factory=DeviceConfig)
    hand: HandConfig = dc.field(default_factory=HandConfig)
    protocol: ProtocolConfig = dc.field(default_factory=ProtocolConfig)
    population: PopulationConfig = dc.field(default_factory=PopulationConfig)
    demo: DemoConfig = dc.field(default_factory=DemoConfig)
    hardware: HardwareConfig = dc.field(default_factory=HardwareConfig)
    # What `ortho-drake emulate` stands in for the real arm with (hardware/ur5_emulator.py).
    emulator: EmulatorConfig = dc.field(default_factory=EmulatorConfig)
    safety: SafetyConfig = dc.field(default_factory=SafetyConfig)
    # Faults injected at the station's ports (ortho_drake/builders/faults.py); none by default.
    faults: list[FaultConfig] = dc.field(default_factory=list)
    simulator: SimulatorConfig = dc.field(default_factory=_default_simulator)


# ----------------------------------------------------------------------------------------------
# Validation


def _check_bound(path: str, value: float, meta: dict) -> None:
    if not math.isfinite(value):
        raise ScenarioError(f"{path} = {value!r}: must be a finite number")
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = meta.get("unit", "")
    if lo is not None and (value <= lo if meta.get("lo_open") else value < lo):
        op = ">" if meta.get("lo_open") else ">="
        raise ScenarioError(f"{path} = {value!r}: must be {op} {lo} ({unit})")
    if hi is not None and (value >= hi if meta.get("hi_open") else value > hi):
        op = "<" if meta.get("hi_open") else "<="
        raise ScenarioError(f"{path} = {value!r}: must be {op} {hi} ({unit})")


def _validate_fields(obj: Any, prefix: str) -> None:
    for f in dc.fields(obj):
        value = getattr(obj, f.name)
        path = f"{prefix}{f.name}"
        if dc.is_dataclass(value):
            _validate_fields(value, path + ".")
        elif "unit" in f.metadata:
            if "n" in f.metadata:
                if len(value) != f.metadata["n"]:
                    raise ScenarioError(
                        f"{path} = {value!r}: must have {f.metadata['n']} elements")
                for i, v in enumerate(value):
                    _check_bound(f"{path}[{i}]", float(v), f.metadata)
            else:  # an int field's value is shown as the int it is
                _check_bound(path, value if isinstance(value, int) else float(value), f.metadata)


MM_LIKE = 3.0  # m: farther from a scanner's or the robot's origin than any patient lies


def validate(s: Scenario) -> Scenario:
    """Checks every range and cross-field rule; raises ScenarioError naming field and value.
    What needs the world the scenario names (its CT, its gaze recording, the fiducials'
    registration, a fault's depth in the bone) is checked by ``builders/preflight_checks.py``."""
    _validate_fields(s, "")
    if s.setting not in SETTINGS:
        raise ScenarioError(f"setting = {s.setting!r}: must be one of {SETTINGS}")
    h = s.hardware
    urls = [("hardware.operator.lcm_url", h.operator.lcm_url)]
    urls += [("hardware.ur5.lcm_url", h.ur5.lcm_url)] if isinstance(h.ur5, LcmUr5Driver) else []
    urls += ([("hardware.gaze.lcm_url", h.gaze.lcm_url)] if isinstance(h.gaze, LcmGazeDriver)
             else [])
    for path, url in urls:
        scheme = url.split("://", 1)[0] if "://" in url else ""
        if scheme not in LCM_PROVIDERS:
            raise ScenarioError(f"{path} = {url!r}: the scheme must be one of LCM's providers "
                                f"{[p + '://' for p in LCM_PROVIDERS]} (e.g. "
                                "udpm://239.255.76.67:7667?ttl=0)")
    if isinstance(h.ur5, LcmUr5Driver) and h.ur5.command_stop_limit < 1:
        raise ScenarioError(f"hardware.ur5.command_stop_limit = {h.ur5.command_stop_limit!r}: "
                            "must be >= 1 (drake-ur-driver's cycles without a command)")
    if s.emulator.control_mode not in UR_CONTROL_MODES:
        raise ScenarioError(f"emulator.control_mode = {s.emulator.control_mode!r}: must be one "
                            f"of {UR_CONTROL_MODES}")
    if not is_simulated(h.gaze) and s.gaze_replay:
        raise ScenarioError(f"hardware.gaze = !{type(h.gaze).__name__} and gaze_replay = "
                            f"{s.gaze_replay!r}: the gaze comes from one of them, not both")
    if is_simulated(h.ur5) != is_simulated(h.ft):
        raise ScenarioError(
            f"hardware.ur5 = !{type(h.ur5).__name__} with hardware.ft = !{type(h.ft).__name__}: "
            "the arm, the bone and the sensor are one world, simulated or real, so both are "
            "simulated or neither (!LcmUr5Driver with !NetFtDriver)")
    if isinstance(h.ft, NetFtDriver) and not 0 < h.ft.port < 65536:
        raise ScenarioError(f"hardware.ft.port = {h.ft.port!r}: must be in 1..65535")
    if isinstance(h.gaze, Hl2ssGazeDriver):
        g = h.gaze
        if not g.host:
            raise ScenarioError("hardware.gaze.host is empty: give the HoloLens 2's address "
                                "(hl2ss server app or Unity plugin running on it)")
        if g.rate not in HL2SS_RATES:
            raise ScenarioError(f"hardware.gaze.rate = {g.rate!r}: the HoloLens 2's eye "
                                f"tracker runs at 30, 60 or 90 Hz")
        for name in ("eet_port", "rc_port", "rus_port", "si_port"):
            if not 0 < getattr(g, name) < 65536:
                raise ScenarioError(f"hardware.gaze.{name} = {getattr(g, name)!r}: must be in "
                                    "1..65535")
    a = s.attention
    if a.alpha0 >= a.alpha1:
        raise ScenarioError(
            f"attention.alpha0 = {a.alpha0!r} must be < attention.alpha1 = {a.alpha1!r}")
    d = s.device
    if d.joint_lower >= d.joint_upper:
        raise ScenarioError(
            f"device.joint_lower = {d.joint_lower!r} must be < device.joint_upper = "
            f"{d.joint_upper!r}")
    if d.parallelogram <= d.upper_arm:
        raise ScenarioError(
            f"device.parallelogram = {d.parallelogram!r} must be longer than device.upper_arm"
            f" = {d.upper_arm!r} (delta closure)")
    lo_hz, hi_hz = s.hand.tremor_band
    if lo_hz >= hi_hz or hi_hz >= 0.5 / s.hand.period:
        raise ScenarioError(
            f"hand.tremor_band = {s.hand.tremor_band!r}: must be increasing and below the "
            f"Nyquist frequency {0.5 / s.hand.period} Hz of hand.period")
    pr = s.protocol
    if pr.distraction_onset not in ("depth", "time"):
        raise ScenarioError(f"protocol.distraction_onset = {pr.distraction_onset!r}: must be "
                            "'depth' or 'time'")
    if pr.distraction_duration >= pr.duration:
        raise ScenarioError(
            f"protocol.distraction_duration = {pr.distraction_duration} s is not shorter than "
            f"the task (protocol.duration = {pr.duration} s)")
    if pr.distraction_onset == "time" and pr.distraction_start + pr.distraction_duration \
            > pr.duration:
        raise ScenarioError(
            f"protocol.distraction_start + distraction_duration = "
            f"{pr.distraction_start + pr.distraction_duration} s ends after the task "
            f"(protocol.duration = {pr.duration} s)")
    if pr.distraction_duration > 0.0 and pr.distraction_onset == "depth" \
            and pr.distraction_depth >= pr.target_depth:
        raise ScenarioError(
            f"protocol.distraction_depth = {pr.distraction_depth} m is not short of "
            f"protocol.target_depth = {pr.target_depth} m: the distraction would never start")
    for f in dc.fields(s.population):
        spread = getattr(s.population, f.name)
        if not (spread.sd >= 0.0 and spread.lo <= spread.mean <= spread.hi):
            raise ScenarioError(
                f"population.{f.name} = {spread}: needs sd >= 0 and lo <= mean <= hi")
    if s.segmenter.min_samples < 2:
        raise ScenarioError(f"segmenter.min_samples = {s.segmenter.min_samples}: must be >= 2")
    if s.segmenter.median_window < 1 or s.segmenter.median_window % 2 == 0:
        raise ScenarioError(f"segmenter.median_window = {s.segmenter.median_window}: must be "
                            "an odd number of samples >= 1 (1: no median)")
    if s.segmenter.gap_fill > s.segmenter.max_gap:
        raise ScenarioError(f"segmenter.gap_fill = {s.segmenter.gap_fill} s must be <= "
                            f"segmenter.max_gap = {s.segmenter.max_gap} s (a longer loss is "
                            "lost tracking, not a gap)")
    poll_ms = 1000.0 / s.segmenter.poll_rate
    if abs(poll_ms - round(poll_ms)) > 1e-9 or round(poll_ms) < 2:
        raise ScenarioError(
            f"segmenter.poll_rate = {s.segmenter.poll_rate} Hz: its period must be a whole "
            "number of milliseconds, at least 2 (every event on the 1 ms grid), e.g. 250 Hz")
    if s.segmenter.poll_rate < s.eye_tracker.rate:
        raise ScenarioError(
            f"segmenter.poll_rate = {s.segmenter.poll_rate} Hz must be >= eye_tracker.rate = "
            f"{s.eye_tracker.rate} Hz, or samples are missed")
    if s.scene.mesh_subdivisions < 0 or s.scene.mesh_subdivisions > 6:
        raise ScenarioError(
            f"scene.mesh_subdivisions = {s.scene.mesh_subdivisions}: must be in [0, 6]")
    if sum(s.gaze.target_weights) <= 0.0:
        raise ScenarioError(f"gaze.target_weights = {s.gaze.target_weights}: must not all be 0")
    if len(s.robot.q_nominal) != 6:
        raise ScenarioError(f"robot.q_nominal = {s.robot.q_nominal!r}: must have 6 elements")
    p = s.patient
    if not p.layers:
        raise ScenarioError("patient.layers: at least one bone layer is needed")
    if p.ct and p.layers != _synthetic_bone():
        raise ScenarioError(
            f"patient.layers given with patient.ct = {p.ct!r}: the CT's density along the plan "
            "replaces the layers; set patient.ct: \"\" to drill the layers")
    for i, layer in enumerate(p.layers):
        _validate_fields(layer, f"patient.layers[{i}].")
    if math.hypot(*p.d_V) == 0.0:
        raise ScenarioError(f"patient.d_V = {p.d_V!r}: the planned direction has zero length")
    if p.frame not in ("RAS", "LPS"):
        raise ScenarioError(f"patient.frame = {p.frame!r}: must be RAS (the CT's V, as NIfTI) "
                            "or LPS (DICOM's patient axes, as most DICOM viewers show)")
    for name, points in (("p_VE", [p.p_VE]), ("fiducials_V", p.fiducials_V),
                         ("fiducials_W", p.fiducials_W)):
        far = max((abs(float(v)) for point in points for v in point), default=0.0)
        if far > MM_LIKE:
            raise ScenarioError(
                f"patient.{name} = {getattr(p, name)!r} m: a coordinate of {far:g} m is more "
                f"than {MM_LIKE:g} m from the origin; these are metres (millimetres from a "
                "viewer divide by 1000)")
    if not p.ct:  # with a CT, the bone along the plan is the preflight's to check
        check_depth_in_bone(s, p.layers)
    sf = s.safety
    period_ms = 1000.0 * sf.period
    if abs(period_ms - round(period_ms)) > 1e-9:
        raise ScenarioError(f"safety.period = {sf.period} s: must be a whole number of "
                            "milliseconds (every event on the 1 ms grid), e.g. 0.002")
    for i, (lo, hi) in enumerate(zip(sf.joint_lower, sf.joint_upper, strict=True)):
        if lo >= hi:
            raise ScenarioError(f"safety.joint_lower[{i}] = {lo!r} must be < "
                                f"safety.joint_upper[{i}] = {hi!r}")
    if s.faults and h.any_real():
        raise ScenarioError(
            f"faults ({len(s.faults)} given) with real devices (hardware): faults are injected "
            "into the simulated station's ports; remove them or simulate every device")
    for i, fault in enumerate(s.faults):
        _validate_fault(fault, f"faults[{i}]", s)
    dm = s.demo
    if len(dm.w_times) != len(dm.w_values) or not dm.w_times:
        raise ScenarioError(
            f"demo.w_times ({len(dm.w_times)} entries) and demo.w_values "
            f"({len(dm.w_values)} entries) must be non-empty and of equal length")
    if any(b <= a_ for a_, b in zip(dm.w_times, dm.w_times[1:], strict=False)):
        raise ScenarioError(f"demo.w_times = {dm.w_times!r}: must be strictly increasing")
    for i, w in enumerate(dm.w_values):
        _check_bound(f"demo.w_values[{i}]", float(w), dict(lo=0.0, hi=1.0, unit="1"))
    sim = s.simulator
    if sim.max_step_size <= 0 or not math.isfinite(sim.max_step_size):
        raise ScenarioError(f"simulator.max_step_size = {sim.max_step_size!r}: must be > 0 (s)")
    schemes = GetIntegrationSchemes()
    if sim.integration_scheme not in schemes:
        raise ScenarioError(f"simulator.integration_scheme = {sim.integration_scheme!r}: must "
                            f"be one of {schemes}")
    if not sim.target_realtime_rate >= 0.0:
        raise ScenarioError(f"simulator.target_realtime_rate = {sim.target_realtime_rate!r}: "
                            "must be >= 0 (0: as fast as possible)")
    if not sim.accuracy > 0.0:
        raise ScenarioError(f"simulator.accuracy = {sim.accuracy!r}: must be > 0")
    return s


def check_depth_in_bone(s: Scenario, layers: list[BoneLayer]) -> None:
    """ScenarioError unless the planned depth ends within ``layers`` (the bone along the
    plan)."""
    path = sum(layer.thickness for layer in layers)
    if s.protocol.target_depth > path:
        raise ScenarioError(
            f"protocol.target_depth = {s.protocol.target_depth!r} m is beyond the bone along the "
            f"plan (patient.layers total {path:.4g} m): the plan leaves the bone")


# Valid sizes per fault kind: (lo, hi, unit); kinds not listed take no size.
FAULT_SIZES = {"gaze_noise": (0.0, 30.0, "deg RMS"), "gaze_bias": (-30.0, 30.0, "deg"),
               "ft_spike": (-500.0, 500.0, "N"), "ft_drift": (-50.0, 50.0, "N/s"),
               "command_delay": (0.001, 1.0, "s"), "hand_spike": (-50.0, 50.0, "N")}


def _validate_fault(fault: FaultConfig, path: str, s: Scenario) -> None:
    if fault.kind not in FAULT_KINDS:
        raise ScenarioError(f"{path}.kind = {fault.kind!r}: must be one of {FAULT_KINDS}")
    _validate_fields(fault, path + ".")
    if fault.kind in FAULT_SIZES:
        lo, hi, unit = FAULT_SIZES[fault.kind]
        _check_bound(f"{path}.size", fault.size, dict(lo=lo, hi=hi, unit=unit))
    if fault.kind == "far_cortex":
        pass  # its depth, past the bone's entry cortex, is the preflight's to check
    elif fault.start >= s.protocol.duration:
        raise ScenarioError(f"{path}.start = {fault.start} s: at or after the end of the run "
                            f"(protocol.duration = {s.protocol.duration} s), it would never act")


# ----------------------------------------------------------------------------------------------
# Loading and dumping


def _check_yaml_against_schema(data: Any, schema: Any, path: str) -> None:
    """Walks raw YAML data against a dataclass type; names the dotted path of what is wrong."""
    hints = typing.get_type_hints(schema)
    if not isinstance(data, dict):
        raise ScenarioError(f"{path.rstrip('.') or 'scenario'}: expected a mapping, got {data!r}")
    fields = {f.name: f for f in dc.fields(schema)}
    for key, value in data.items():
        where = f"{path}{key}"
        if key not in fields:
            close = difflib.get_close_matches(str(key), fields, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ScenarioError(f"{where}: unknown key ({hint}known: {sorted(fields)})")
        _check_value(value, hints[key], where, fields[key].metadata)


def _check_value(value: Any, hint: Any, where: str, metadata=None) -> None:
    """One raw YAML value against its field's type: the number rules every field shares (a
    float is finite, infinite only where the field says so; an integer is not negative)."""
    metadata = metadata or {}
    origin = typing.get_origin(hint)
    if dc.is_dataclass(hint):
        _check_yaml_against_schema(value, hint, where + ".")
    elif origin is list:
        if not isinstance(value, list):
            raise ScenarioError(f"{where} = {value!r}: expected a list")
        (item,) = typing.get_args(hint)
        for i, v in enumerate(value):
            _check_value(v, item, f"{where}[{i}]", metadata)
    elif origin in (typing.Union, types.UnionType):
        _check_device(value, typing.get_args(hint), where)
    elif hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(f"{where} = {value!r}: expected a number")
        if math.isnan(value) or (math.isinf(value) and not metadata.get("infinite_ok")):
            raise ScenarioError(f"{where} = {value!r}: must be a finite number")
    elif hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where} = {value!r}: expected an integer")
        if value < 0:
            raise ScenarioError(f"{where} = {value!r}: must be a non-negative integer")
    elif hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{where} = {value!r}: expected true or false")
    elif hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{where} = {value!r}: expected a string")


def _check_device(value: Any, kinds: tuple[type, ...], where: str) -> None:
    """A ``hardware`` device: a mapping tagged with one of ``kinds`` (its dataclass's name),
    or untagged for the first (the simulated device)."""
    names = {kind.__name__: kind for kind in kinds}
    tags = ", ".join(f"!{name}" for name in names)
    device = where.rsplit(".", 1)[-1]
    if isinstance(value, TaggedMapping):
        if value.tag not in names:
            raise ScenarioError(f"{where}: !{value.tag} is not a kind of {device} (one of "
                                f"{tags})")
        _check_yaml_against_schema(dict(value), names[value.tag], where + ".")
        return
    if not isinstance(value, dict):
        raise ScenarioError(f"{where} = {value!r}: expected a mapping tagged with one of {tags}")
    if "driver" in value:
        rest = {k: v for k, v in value.items() if k != "driver"}
        tag = (kinds[0].__name__ if value["driver"] == "sim"
               else OLD_DRIVER_SPELLING.get((device, value["driver"])))
        fields = yaml.safe_dump(rest, default_flow_style=True, width=1e9).strip() if rest else "{}"
        new = f"{device}: !{tag} {fields}" if tag else f"{device}: one of {tags}"
        raise ScenarioError(f"{where}.driver = {value['driver']!r} is the old spelling: the "
                            f"driver is chosen by a YAML tag now, write {new}")
    extra = sorted(set(value) - {f.name for f in dc.fields(kinds[0])})
    owner = next((kind for kind in kinds[1:]
                  if set(extra) <= {f.name for f in dc.fields(kind)}), None)
    if extra and owner is not None:
        raise ScenarioError(
            f"{where}: {extra} without a tag are fields of !{owner.__name__}, and an untagged "
            f"{device} is !{kinds[0].__name__}: write {device}: !{owner.__name__} {{...}} (also "
            "over a scenario file that already chose it)")
    _check_yaml_against_schema(value, kinds[0], where + ".")


def _check_kept_devices(raw: Any, before: Scenario, where: str) -> None:
    """An untagged device in an override is the simulated kind: refused where the scenario it
    overrides had chosen a driver (it would silently become simulated)."""
    hardware = raw.get("hardware") if isinstance(raw, dict) else None
    if not isinstance(hardware, dict):
        return
    for device, value in hardware.items():
        current = getattr(before.hardware, device, None)
        if (isinstance(value, dict) and not isinstance(value, TaggedMapping)
                and current is not None and not isinstance(current, OperatorConfig)
                and not is_simulated(current)):
            kind = type(current).__name__
            raise ScenarioError(
                f"{where}: hardware.{device} without a tag is the simulated device, but the "
                f"scenario it overrides has !{kind}: write {device}: !{kind} {{...}} to change "
                f"the driver's fields")


def _simulator_schema() -> type:
    # SimulatorConfig is a pybind class, not a dataclass: describe its fields for the checker.
    return dc.make_dataclass("SimulatorConfig", [
        ("integration_scheme", str), ("max_step_size", float), ("accuracy", float),
        ("use_error_control", bool), ("start_time", float), ("target_realtime_rate", float),
        ("publish_every_time_step", bool)])


def _schema_for_check(schema: type) -> type:
    """The scenario schema with Drake's SimulatorConfig replaced by a dataclass twin."""
    fields = []
    hints = typing.get_type_hints(schema)
    for f in dc.fields(schema):
        hint = hints[f.name]
        if hint is SimulatorConfig:
            hint = _simulator_schema()
        fields.append((f.name, hint))
    return dc.make_dataclass(schema.__name__, fields)


class TaggedMapping(dict):
    """A YAML mapping with a type tag (``!LcmUr5Driver {...}``), as the schema check reads it."""

    def __init__(self, tag: str, items: dict):
        super().__init__(items)
        self.tag = tag


class UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (YAML 1.2 forbids it;
    PyYAML and Drake's reader keep the last silently, so a second ``haptic:`` would undo the
    first without a word)."""

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"key {key!r} is given twice in one mapping (first at line "
                    f"{seen[key].line + 1})", key_node.start_mark)
            seen[key] = key_node.start_mark
        return super().construct_mapping(node, deep)


def _construct_tagged(loader: UniqueKeyLoader, suffix: str, node: yaml.Node) -> TaggedMapping:
    if not isinstance(node, yaml.MappingNode):
        raise yaml.constructor.ConstructorError(
            None, None, f"the tag !{suffix} must be on a mapping ({{}} for no fields)",
            node.start_mark)
    return TaggedMapping(suffix, loader.construct_mapping(node, deep=True))


UniqueKeyLoader.add_multi_constructor("!", _construct_tagged)


def _parse_yaml(text: str, where: str) -> Any:
    """YAML text as Python data; a syntax error or a key given twice is a ScenarioError naming
    ``where``, the line, the column and the problem."""
    try:
        return yaml.load(text, Loader=UniqueKeyLoader)  # a SafeLoader, refusing repeated keys
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ScenarioError(f"{where}: YAML syntax error{at}: {problem}") from None


def _read_scenario_file(filename: str | Path) -> tuple[Path, dict]:
    """The scenario file's path and its mapping of scenario names (ScenarioError naming the
    file if it cannot be found or read, is not text, or is not such a mapping)."""
    try:
        path = find_file(filename, "scenario file")
        text = path.read_text()
    except (MissingFileError, OSError) as e:
        raise ScenarioError(str(e)) from None
    except UnicodeDecodeError as e:
        raise ScenarioError(f"scenario file {str(filename)!r}: not a text (YAML) file "
                            f"(byte {e.start} is not UTF-8)") from None
    raw = _parse_yaml(text, str(filename)) or {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{filename}: expected a mapping of scenario names")
    return path, raw


def scenario_names(filename: str | Path) -> list[str]:
    """The names of the scenarios in a scenario file, sorted (ScenarioError if it cannot be
    read or is not a mapping of names)."""
    return sorted(_read_scenario_file(filename)[1])


def load_scenario(filename: str | Path | None = None, scenario_name: str | None = None,
                  scenario_text: str = "{}") -> Scenario:
    """Loads a Scenario: defaults, then ``scenario_name`` from ``filename``, then the overrides
    in ``scenario_text`` (YAML), then validation.

    ``filename`` holds a mapping from scenario names to scenarios (like hardware_sim's
    ``example_scenarios.yaml``); the shipped ``scenarios.yaml`` is found by that name from any
    folder (``ortho_drake/config/resources.py``). Without it the built-in defaults are used, and a
    ``scenario_name`` is an error (there is nothing to look it up in).
    """
    check_schema = _schema_for_check(Scenario)
    scenario = Scenario()
    if filename is None and scenario_name is not None:
        names = scenario_names(SCENARIOS)
        raise ScenarioError(
            f"scenario name {scenario_name!r} needs a scenario file to look it up in, e.g. "
            f"--scenario_file diagrams/scenarios.yaml (shipped; names: {', '.join(names)})")
    if filename is not None:
        path, raw = _read_scenario_file(filename)
        if scenario_name is None:
            raise ScenarioError(f"{filename}: give a scenario name, one of {sorted(raw)}")
        if scenario_name not in raw:
            raise ScenarioError(
                f"scenario name {scenario_name!r} not in {filename} (has {sorted(raw)})")
        _check_yaml_against_schema(raw[scenario_name] or {}, check_schema, "")
        scenario = yaml_load_typed(schema=Scenario, filename=str(path),
                                   child_name=scenario_name, defaults=scenario)
        _paths_from_folder(scenario, path.parent)
    raw_text = _parse_yaml(scenario_text, "scenario text") or {}
    _check_yaml_against_schema(raw_text, check_schema, "")
    _check_kept_devices(raw_text, scenario, "scenario text")
    scenario = yaml_load_typed(schema=Scenario, data=scenario_text, defaults=scenario)
    return validate(scenario)


def _paths_from_folder(scenario: Scenario, folder: Path) -> None:
    """A scenario file's relative ``patient.ct`` and ``gaze_replay`` are the files beside it
    (where the user keeps them together), when they are there; otherwise they stay as written
    (the working folder's, or a shipped file's name)."""
    for config, field in ((scenario.patient, "ct"), (scenario, "gaze_replay")):
        value = getattr(config, field)
        if value and value != "phantom" and not Path(value).is_absolute() \
                and (folder / value).exists():
            setattr(config, field, str(folder / value))


def dump_scenario(scenario: Scenario) -> str:
    """The scenario as YAML text that :func:`load_scenario` reads back to an equal Scenario."""
    return yaml_dump_typed(scenario)


def with_overrides(scenario: Scenario, overrides: dict[str, Any]) -> Scenario:
    """``scenario`` with the dotted fields of ``overrides`` (e.g. ``{"attention.alpha0": 0.2}``)
    set, checked like a scenario file (unknown field, wrong type, out of range: ScenarioError
    naming it)."""
    tree: dict = {}
    for field, value in overrides.items():
        *sections, name = field.split(".")
        node = tree
        for section in sections:
            node = node.setdefault(section, {})
            if not isinstance(node, dict):
                raise ScenarioError(f"{field}: {section} is set as a value and as a section")
        node[name] = value
    _check_fields_are_leaves(tree, Scenario, "")
    _check_yaml_against_schema(tree, _schema_for_check(Scenario), "")
    _check_kept_devices(tree, scenario, "overrides")
    text = yaml.safe_dump(tree, default_flow_style=True)
    return validate(yaml_load_typed(schema=Scenario, data=text, defaults=scenario))


def _check_fields_are_leaves(tree: dict, schema: Any, path: str) -> None:
    hints = typing.get_type_hints(schema)
    for key, value in tree.items():
        hint = hints.get(key)  # unknown keys: the schema check names them
        if dc.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ScenarioError(f"{path}{key}: a section, not a field (its fields: "
                                    f"{sorted(f.name for f in dc.fields(hint))})")
            _check_fields_are_leaves(value, hint, f"{path}{key}.")
