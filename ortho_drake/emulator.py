"""The driver emulator: the simulated world behind the real devices' messages.

``build_emulator(scenario)`` is the station's simulated arm, bone and Mini40
(``station.add_simulated_world``) with no Drake ports to the outside: the arm takes
drake-ur-driver's ``lcmt_ur_command`` and publishes ``lcmt_ur_status`` on the scenario's
``hardware.ur5`` LCM URL and channels (``drivers/ur5_lcm.py``), and the Mini40 is served as a Net
F/T box's RDT stream on ``hardware.ft.address``:``port`` (``drivers/netft_rdt.py``). So a station
built with ``hardware.ur5.driver: lcm`` and ``hardware.ft.driver: netft`` runs against it exactly
as against the real kit, and sees no ground truth. ``ortho-drake emulate`` runs it in real time.
"""

from __future__ import annotations

from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem

from ortho_drake.drivers.netft_rdt import NetFtServer
from ortho_drake.drivers.ur5_lcm import add_ur5_lcm_emulator
from ortho_drake.geometry import TaskGeometry, task_geometry
from ortho_drake.scenario import Scenario
from ortho_drake.station import add_simulated_world


def build_emulator(scenario: Scenario, geometry: TaskGeometry | None = None,
                   lcm: DrakeLcm | None = None, status_period: float | None = None) -> Diagram:
    """The emulator Diagram for ``scenario`` (its ``hardware`` section says where to speak);
    ``lcm`` defaults to a DrakeLcm on ``hardware.ur5.lcm_url``; the arm's status goes out
    every ``status_period`` s (default the command period: a CB3 runs both at 125 Hz)."""
    status_period = status_period or scenario.hardware.ur5.command_period
    geometry = geometry or task_geometry(scenario)
    hardware = scenario.hardware
    lcm = lcm or DrakeLcm(hardware.ur5.lcm_url)
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))
    world = add_simulated_world(builder, scenario, geometry)
    add_ur5_lcm_emulator(builder, hardware.ur5, world.ur5, lcm, scenario.robot.time_step,
                         status_period)
    server = builder.AddNamedSystem("netft_server", NetFtServer(
        hardware.ft, scenario.ft_sensor.period))
    builder.Connect(world.ft_wrench, server.GetInputPort("wrench_S"))
    builder.Connect(world.ft_saturated, server.GetInputPort("saturated"))
    diagram = builder.Build()
    diagram.set_name("emulator")
    return diagram
