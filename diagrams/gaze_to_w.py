"""The gaze side alone in a script: the simulated surgeon's eyes, the headset, the ray caster,
the fixation segmenter, the attention level (eq. 1) and the weight w (eq. 2), one Diagram
(``builders/attention_pipeline.py``) simulated for a few seconds with a distraction in it.

    python diagrams/gaze_to_w.py [--duration 14] [--scenario_text YAML]

Prints, as JSON, the mean attention level α and weight w before the distraction, during it
(its last second) and after it.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from ortho_drake.builders.attention_pipeline import run_gaze_only
from ortho_drake.builders.preflight_checks import preflight
from ortho_drake.config.scenario import load_scenario, with_overrides

DISTRACTION = {"protocol.distraction_onset": "time", "protocol.distraction_start": 5.0,
               "protocol.distraction_duration": 5.0}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=14.0, help="s simulated (14)")
    parser.add_argument("--scenario_text", default="{}", help="YAML overriding fields")
    args = parser.parse_args(argv)
    scenario = with_overrides(load_scenario(scenario_text=args.scenario_text), DISTRACTION)
    scenario.setting = "shared"
    logs = run_gaze_only(preflight(scenario), args.duration)
    start = scenario.protocol.distraction_start
    end = start + scenario.protocol.distraction_duration

    def mean(name: str, lo: float, hi: float) -> float:
        t = logs[f"t_{name}"]
        return float(np.mean(logs[name][(t >= lo) & (t < hi), 0]))

    figures = {f"{name}_{phase}": mean(name, lo, hi) for name in ("alpha", "w")
               for phase, (lo, hi) in {"before": (start - 2.0, start),
                                       "distracted": (end - 1.0, end),
                                       "after": (args.duration - 1.0, args.duration)}.items()}
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
