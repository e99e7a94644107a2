"""One robot-setting trial built and simulated in a script: the scenario, its preflight, the
trial Diagram (station + controller + participant, joined by port name), Drake's Simulator.

    python diagrams/drill_one_hole.py [--duration 5] [--scenario_text YAML]

Prints, as JSON, the drill's depth and the thrust at the end, and over the last second the
handle's mean speed down the axis (under full robot control the device drives itself at the
paper's v_drill, ``haptic.v_drill``) and the drill's, which the affine map (eq. 3) makes the
handle's divided by ``map.k_scale``.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from pydrake.systems.analysis import Simulator

from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.builders.trial import build_trial
from ortho_drake.config.scenario import load_scenario


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=5.0, help="s simulated (5)")
    parser.add_argument("--scenario_text", default="{}", help="YAML overriding fields")
    args = parser.parse_args(argv)
    scenario = preflight(load_scenario(scenario_text=args.scenario_text))
    scenario.setting = "robot"
    trial = build_trial(scenario, log=False)
    simulator = Simulator(trial.diagram)
    context = simulator.get_mutable_context()
    station = trial.subsystem("station")
    depth = station.GetOutputPort("truth.depth")

    handle = station.GetOutputPort("omega.x_Th")

    def now(port) -> np.ndarray:
        return np.asarray(port.Eval(station.GetMyContextFromRoot(context)), float)

    simulator.AdvanceTo(args.duration - 1.0)
    depth0, handle0 = now(depth)[0], now(handle)[2]
    simulator.AdvanceTo(args.duration)
    figures = {"depth_m": now(depth)[0], "thrust_N": now(station.GetOutputPort("truth.thrust"))[0],
               "handle_speed_m_per_s": now(handle)[2] - handle0,
               "drill_speed_m_per_s": now(depth)[0] - depth0,
               "v_drill_m_per_s": scenario.haptic.v_drill, "k_scale": scenario.map.k_scale}
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
