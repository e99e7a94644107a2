"""The driver emulator: the simulated world behind the real devices' messages.

``build_emulator(scenario)`` is the station's simulated arm, bone and Mini40
(``station.add_simulated_world``) with no Drake ports to the outside: the arm stands behind
drake-ur-driver's rules (``hardware/ur5_emulator.py``: commands taken only in the driver's
control mode and within ``expire_sec`` of its clock, stopj after ``command_stop_limit`` empty
cycles, speedj at 40 rad/s^2, status at 125 Hz) on the scenario's ``hardware.ur5`` LCM URL and
channels, and the Mini40 is served as a Net F/T box's RDT stream on
``hardware.ft.address``:``port`` (``hardware/netft_rdt.py``). So a station built with
``hardware: {ur5: !LcmUr5Driver, ft: !NetFtDriver}`` runs against it as against the
real kit, and sees no ground truth. ``ortho-drake emulate`` runs it in real time; the
scenario's ``emulator`` section sets the driver's control mode and switches on the failures a
test needs (a protective stop, skipped commands, late statuses, a clock offset).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem

from ortho_drake.builders.station import add_simulated_world
from ortho_drake.config.scenario import Scenario
from ortho_drake.hardware.clock import Clock
from ortho_drake.hardware.netft_rdt import NetFtServer
from ortho_drake.hardware.ur5_emulator import add_ur5_lcm_emulator, emulated_arm
from ortho_drake.patient.geometry import TaskGeometry, task_geometry


def build_emulator(scenario: Scenario, geometry: TaskGeometry | None = None,
                   lcm: DrakeLcm | None = None, clock: Clock | None = None) -> Diagram:
    """The emulator Diagram for ``scenario`` (its ``hardware`` section says where to speak, its
    ``emulator`` section how the driver behaves); ``lcm`` defaults to a DrakeLcm on
    ``hardware.ur5.lcm_url``, ``clock`` (the driver PC's) to the wall clock
    ``emulator.clock_offset`` ahead."""
    geometry = geometry or task_geometry(scenario)
    hardware = scenario.hardware
    # The arm starts where the scenario left it; the world (the bone, the plan) stays put.
    start = dataclasses.replace(geometry, q0=geometry.q0 + np.asarray(
        scenario.emulator.start_offset, float))
    lcm = lcm or DrakeLcm(hardware.ur5.lcm_url)
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    world = add_simulated_world(builder, emulated_arm(scenario), start)
    add_ur5_lcm_emulator(builder, scenario, world.ur5, lcm, clock)
    server = builder.AddNamedSystem("netft_server", NetFtServer(
        hardware.ft, scenario.ft_sensor.period))
    builder.Connect(world.ft_wrench, server.GetInputPort("wrench_S"))
    builder.Connect(world.ft_saturated, server.GetInputPort("saturated"))
    diagram = builder.Build()
    diagram.set_name("emulator")
    return diagram
