"""The ``ortho-drake`` command line.

    ortho-drake simulate [--scenario_file F --scenario_name N] [--scenario_text YAML]
                         [--setting robot|human|shared|schedule] [--out DIR] [--graphviz FILE]
                         [--meshcat] [--record FILE.html]
    ortho-drake haptic-demo [scenario options] [--setting S] [--out DIR] [--graphviz FILE]
                                              the haptic side alone, stand-in thrust
    ortho-drake study [scenario options] [--out DIR] [-n P] [--workers W] [--replay P:SETTING]
                                              the simulated user study (all three settings)

Scenarios follow Drake's ``hardware_sim``: a file of named scenarios, one name in it, and YAML
text that overrides fields, e.g. ``--scenario_text "{attention: {alpha0: 0.2}}"``. Without a
file the built-in defaults (the paper's Table I) are used.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ortho_drake.scenario import Scenario, ScenarioError, load_scenario, validate


def _add_scenario_args(parser: argparse.ArgumentParser, out: str) -> None:
    """The options every sub-command takes: the scenario and the output folder."""
    parser.add_argument("--scenario_file", type=Path, default=None,
                        help="YAML file of named scenarios (e.g. diagrams/scenarios.yaml)")
    parser.add_argument("--scenario_name", default=None, help="scenario name in the file")
    parser.add_argument("--scenario_text", default="{}",
                        help="YAML overriding scenario fields, e.g. \"{haptic: {v_drill: 0.002}}\"")
    parser.add_argument("--out", type=Path, default=Path(out),
                        help=f"output folder for logs and summaries (default: {out})")


def _add_single_run_args(parser: argparse.ArgumentParser) -> None:
    """The options of a single run (simulate, haptic-demo)."""
    parser.add_argument("--setting", default=None,
                        help="override the scenario's setting (robot, human, shared, schedule)")
    parser.add_argument("--graphviz", type=Path, default=None,
                        help="write the Diagram's wiring (Graphviz dot) to this file")


def _scenario(args: argparse.Namespace) -> Scenario:
    scenario = load_scenario(args.scenario_file, args.scenario_name, args.scenario_text)
    if getattr(args, "setting", None) is not None:
        scenario.setting = args.setting
        validate(scenario)
    return scenario


def _print_summary(title: str, summary: dict) -> None:
    print(title)
    for key, value in summary.items():
        print(f"  {key:28s} {value: .6g}")


def _simulate(args: argparse.Namespace) -> int:
    from ortho_drake.metrics import trial_summary
    from ortho_drake.trial import build_trial, run_trial

    scenario = _scenario(args)
    if args.graphviz is not None:
        args.graphviz.write_text(build_trial(scenario).diagram.GetGraphvizString(max_depth=2))
    if args.meshcat or args.record is not None:
        summary = trial_summary(_simulate_with_meshcat(args, scenario))
    else:
        _, summary = run_trial(scenario, args.out)
    _print_summary(f"drilling trial, setting = {scenario.setting}, seed = {scenario.seed}",
                   summary)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"logs: {args.out / 'trial.npz'}")
    return 0


def _simulate_with_meshcat(args: argparse.Namespace, scenario: Scenario) -> dict:
    """The trial drawn in Meshcat (live with ``--meshcat``, recorded with ``--record``);
    writes and returns its logs."""
    from ortho_drake.logs import write_npz
    from ortho_drake.replay import local_meshcat, simulate_with_meshcat

    # Live: the usual port from 7000, a URL to open; a recording only: any free port.
    meshcat = local_meshcat(port=None if args.meshcat else 0)
    stop = None
    if args.meshcat:
        from ortho_drake.meshcat_controls import MeshcatDistraction

        scenario.simulator.target_realtime_rate = 1.0
        print(f"Meshcat: {meshcat.web_url()}\n  you are the surgeon: the slider pushes the "
              f"handle, \"{MeshcatDistraction.START}\" / \"{MeshcatDistraction.END}\" "
              "replace the protocol's distraction, \"setting: ...\" switches w's source, "
              "Stop ends the run")
        meshcat.AddButton("Stop")

        def stop():
            return meshcat.GetButtonClicks("Stop") > 0
    logs = simulate_with_meshcat(scenario, meshcat, args.record, args.meshcat, stop)
    if args.record is not None:
        print(f"replay: {args.record}")
    write_npz(args.out / "trial.npz", logs)
    return logs


def _haptic_demo(args: argparse.Namespace) -> int:
    from ortho_drake.haptic_demo import build_haptic_demo, run_haptic_demo

    scenario = _scenario(args)
    if args.graphviz is not None:
        args.graphviz.write_text(build_haptic_demo(scenario).diagram.GetGraphvizString())
    summary = run_haptic_demo(scenario, args.out)
    _print_summary(f"haptic demo, setting = {scenario.setting}, seed = {scenario.seed}", summary)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"logs: {args.out / 'haptic_demo.npz'}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from ortho_drake.study import StudyError, format_table, run_study

    scenario = _scenario(args)
    out = args.out
    try:
        summary = run_study(scenario, args.participants, out, args.workers, progress=True,
                            replay=args.replay)
    except StudyError as e:
        print(f"ortho-drake: {e}", file=sys.stderr)
        return 2
    print(format_table(summary))
    print(f"outputs: {out}/ (trials.csv, summary.json, fig_metrics.png, fig_overview.png, "
          "trials/*.npz)")
    if args.replay is not None:
        from ortho_drake.study import parse_replay, replay_path

        print(f"replay: {replay_path(out, *parse_replay(args.replay, args.participants))}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ortho-drake", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate one drilling trial (the whole loop)")
    _add_scenario_args(sim, "out")
    _add_single_run_args(sim)
    sim.add_argument("--meshcat", action="store_true",
                     help="show the scene live in Meshcat at real time (prints the URL)")
    sim.add_argument("--record", type=Path, default=None,
                     help="write a self-contained replay of the run to this .html file")
    demo = sub.add_parser("haptic-demo", help="the haptic side alone, with a stand-in thrust")
    _add_scenario_args(demo, "out")
    _add_single_run_args(demo)
    study = sub.add_parser("study", help="the user study: participants x 3 settings (each "
                           "trial's setting is the study's, so --setting does not apply)")
    _add_scenario_args(study, "out/study")
    study.add_argument("-n", "--participants", type=int, default=3,
                       help="number of virtual participants (default 3, as the paper)")
    study.add_argument("--workers", type=int, default=None,
                       help="parallel worker processes (default: one per core)")
    study.add_argument("--replay", metavar="P:SETTING", default=None,
                       help="also write a Meshcat replay of one trial, e.g. 0:shared "
                            "(OUT/replay_p0_shared.html)")
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "haptic-demo":
            return _haptic_demo(args)
        if args.command == "study":
            return _study(args)
    except ScenarioError as e:
        print(f"ortho-drake: scenario error: {e}", file=sys.stderr)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
