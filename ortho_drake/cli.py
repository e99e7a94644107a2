"""The ortho-drake command line: one drilling trial, the haptic side alone, the user study.

Scenarios follow Drake's hardware_sim: a file of named scenarios, one name in it, and YAML text
that overrides fields. Without a file the built-in defaults (the paper's Table I) are used."""

# Each command imports what it runs inside its function: Drake, trimesh, Dask and matplotlib
# together take seconds to import, which --help and a mistake's one-line refusal should not.

from __future__ import annotations

import argparse
import contextlib
import difflib
import json
import logging
import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

from ortho_drake.config.resources import project_version
from ortho_drake.config.scenario import (
    OmegaSdkDriver,
    Scenario,
    ScenarioError,
    is_simulated,
    load_scenario,
    validate,
)

EXAMPLES = """examples:
  ortho-drake study                                     # the paper's study, 3 participants
  ortho-drake simulate                                  # one trial, full robot control
  ortho-drake simulate --setting shared                 # w from the simulated surgeon's gaze
  ortho-drake simulate --setting human --scenario_text "{hand: {preferred_speed: 0.002}, seed: 4}"
  ortho-drake simulate --scenario_file diagrams/scenarios.yaml --scenario_name human_lumbar
  ortho-drake simulate --setting shared --scenario_text "{gaze_replay: example_gaze.csv}"
  ortho-drake simulate --graphviz diagram.dot           # the Diagram's wiring only
  ortho-drake simulate --setting shared --meshcat       # live in Meshcat, at real time
  ortho-drake simulate --setting shared --record replay.html
  ortho-drake study -n 12 --scenario_text "{attention: {alpha0: 0.2, T: 3.0}}"
  ortho-drake study -n 30 --scheduler tcp://127.0.0.1:8786   # on a running Dask scheduler
  ortho-drake sweep --vary attention.alpha0=0.05,0.1,0.2 --vary attention.T=1,2,4 --settings shared
  ortho-drake sweep --spec my_sweep.yaml -n 6
  ortho-drake faults                                    # the fault campaign, every setting
  ortho-drake faults --only ft_dropout_0.5s,far_cortex_20mm --settings robot
  ortho-drake simulate --scenario_text "{faults: [{kind: ft_spike, start: 20, size: 100}]}"
  ortho-drake patient                                   # the plan check, the bone surface
  ortho-drake haptic-demo --scenario_file diagrams/scenarios.yaml --scenario_name haptic_schedule
  ortho-drake emulate --scenario_file diagrams/scenarios.yaml --scenario_name emulated_hardware
  ortho-drake home --dry-run                            # the arm's start configuration q0
  ortho-drake home --scenario_file lab.yaml --scenario_name kit    # move the real arm to q0
  ortho-drake ft-calibrate --scenario_file lab.yaml --scenario_name kit --out calibration

Mistakes (a scenario value, a file, an option) end with exit code 2 and a message naming the
field or file and the rule; add --debug for the Python traceback."""


class UsageError(ValueError):
    """A user mistake found by the command line itself (an option, a file to write)."""


def _user_errors() -> tuple[type[BaseException], ...]:
    """The exceptions that are the user's mistakes, not the program's."""
    from ortho_drake.config.resources import MissingFileError
    from ortho_drake.framework.realtime_scheduling import RealtimePriorityError
    from ortho_drake.hardware.hl2ss_si import HandNotTrackedError
    from ortho_drake.hardware.omega_sdk import HardwareUnavailableError
    from ortho_drake.hardware.raw_lcm import LcmUnavailableError
    from ortho_drake.hardware.ur5_link import HardwareError
    from ortho_drake.patient.registration import RegistrationError
    from ortho_drake.robot.ur5_ik import UnreachablePlanError
    from ortho_drake.study.results import ResultsError
    from ortho_drake.study.study import StudyError
    from ortho_drake.study.workers import SchedulerError
    from ortho_drake.systems.station.gaze_replay import GazeCsvError

    return (ScenarioError, GazeCsvError, StudyError, UnreachablePlanError, MissingFileError,
            UsageError, HardwareUnavailableError, ResultsError, SchedulerError, HardwareError,
            LcmUnavailableError, RegistrationError, HandNotTrackedError, RealtimePriorityError)


# ---------------------------------------------------------------------------------------------
# Options


def _common(out: str) -> argparse.ArgumentParser:
    """The options every sub-command takes: the scenario, the output folder, verbosity."""
    parser = argparse.ArgumentParser(add_help=False)
    # Spelled with underscores as Drake's hardware_sim spells them, and with hyphens as this
    # command line's other options are: a user types either.
    parser.add_argument("--scenario_file", "--scenario-file", dest="scenario_file", type=Path,
                        default=None, metavar="FILE",
                        help="YAML file of named scenarios (the shipped diagrams/scenarios.yaml "
                             "is found by that name from any folder)")
    parser.add_argument("--scenario_name", "--scenario-name", dest="scenario_name",
                        default=None, metavar="NAME",
                        help="scenario name in the file (needs --scenario_file)")
    parser.add_argument("--scenario_text", "--scenario-text", dest="scenario_text",
                        default="{}", metavar="YAML",
                        help="YAML overriding scenario fields, e.g. \"{haptic: {v_drill: 0.002}}\"")
    parser.add_argument("--out", type=Path, default=Path(out),
                        help=f"output folder (default: {out}); checked writable before running")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error")
    return parser


def _single_run(parser: argparse.ArgumentParser) -> None:
    """The options of a single run (simulate, haptic-demo)."""
    parser.add_argument("--setting", default=None,
                        help="override the scenario's setting (robot, human, shared, schedule)")
    parser.add_argument("--graphviz", type=Path, default=None,
                        help="write the Diagram's wiring (Graphviz dot) to this file and stop; "
                             "with --run, then simulate too")
    parser.add_argument("--run", action="store_true",
                        help="with --graphviz: simulate after writing the wiring")


def _parser() -> argparse.ArgumentParser:
    formatter = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(prog="ortho-drake", description=__doc__,
                                     epilog=EXAMPLES, formatter_class=formatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {project_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser("simulate", parents=[_common("out")], formatter_class=formatter,
                         help="simulate one drilling trial (the whole loop)",
                         description="Simulates one drilling trial and writes trial.npz and "
                                     "summary.json to --out.", epilog=EXAMPLES)
    _single_run(sim)
    sim.add_argument("--meshcat", action="store_true",
                     help="show the scene live in Meshcat at real time (prints the URL)")
    sim.add_argument("--record", type=Path, default=None,
                     help="write a self-contained replay of the run to this .html file")
    demo = sub.add_parser("haptic-demo", parents=[_common("out")], formatter_class=formatter,
                          help="the haptic side alone, with a stand-in thrust",
                          description="The omega.3 model, the shared impedance law and the "
                                      "participant against a stand-in thrust (no robot); "
                                      "writes haptic_demo.npz and summary.json.")
    _single_run(demo)
    study = sub.add_parser("study", parents=[_common("out/study")], formatter_class=formatter,
                           help="the user study: participants x the three settings",
                           description="Runs P participants x robot, human and shared "
                                       "control (each trial's setting is the study's, so "
                                       "--setting does not apply) and writes the table, the "
                                       "figures and every trial's logs to --out.",
                           epilog=EXAMPLES)
    study.add_argument("-n", "--participants", type=int, default=3,
                       help="number of virtual participants (default 3, as the paper)")
    _where_trials_run(study)
    study.add_argument("--replay", metavar="P:SETTING", default=None,
                       help="also write a Meshcat replay of one trial, e.g. 0:shared "
                            "(OUT/replay_p0_shared.html)")
    sweep = sub.add_parser(
        "sweep", parents=[_common("out/sweep")], formatter_class=formatter,
        help="the study at every point of a grid of scenario overrides",
        description="Runs the study's participants x settings at every point of a sweep: a "
                    "YAML spec (--spec: grid: {field: [values]}, points: [{field: value}], "
                    "participants:, settings:) and/or --vary FIELD=V1,V2,... (added to the "
                    "grid). Every point is checked before any trial runs. Writes OUT/trials.csv "
                    "(a row per trial, every varied field a column), OUT/sweep_summary.json and "
                    "OUT/fig_sweep_<field>.png, and prints each metric per point.",
        epilog=EXAMPLES)
    sweep.add_argument("--spec", type=Path, default=None, help="the sweep spec (YAML)")
    sweep.add_argument("--vary", action="append", default=[], metavar="FIELD=V1,V2,...",
                       help="a dotted scenario field and its values (repeatable: a grid)")
    sweep.add_argument("-n", "--participants", type=int, default=None,
                       help="participants per point (default: the spec's, else 3)")
    sweep.add_argument("--settings", default=None,
                       help="comma-separated settings (default: the spec's, else all three)")
    _where_trials_run(sweep)
    emulate = sub.add_parser(
        "emulate", parents=[_common("out")], formatter_class=formatter,
        help="the simulated arm, bone and F/T sensor behind the real devices' messages",
        description="Runs the simulated world in real time as the hardware would appear: the "
                    "UR5 as drake-ur-driver over LCM, the Mini40 as a Net F/T box's RDT "
                    "stream, where the scenario's hardware section says (its drivers must be "
                    "lcm and netft). Another process then runs `ortho-drake simulate` with the "
                    "same scenario against it.")
    emulate.add_argument("--duration", type=float, default=None,
                         help="stop after this many seconds (default: until interrupted)")
    headset = sub.add_parser(
        "emulate-headset", parents=[_common("out")], formatter_class=formatter,
        help="a stand-in HoloLens 2 serving hl2ss's eye-tracking stream from a recording",
        description="Serves hl2ss's extended eye tracking (and its clock offset) where the "
                    "scenario's hardware.gaze (!Hl2ssGazeDriver) connects, playing a gaze "
                    "recording (the project's CSV) in a loop, so a trial with the headset's "
                    "driver runs without a headset.")
    headset.add_argument("--recording", type=Path, default=None,
                         help="gaze CSV to play (default: the scenario's gaze_replay, else "
                              "the shipped example_gaze.csv)")
    headset.add_argument("--duration", type=float, default=None,
                         help="stop after this many seconds (default: until interrupted)")
    headset.add_argument("--simulated-eyes", type=float, default=None, metavar="SECONDS",
                         help="serve the scenario's simulated participant's eyes instead of a "
                              "recording: this many seconds of them, simulated first, in a "
                              "loop")
    headset.add_argument("--uncalibrated", action="store_true",
                         help="report the eye calibration as not valid")
    headset.add_argument("--unlocated", action="store_true",
                         help="report the headset as unable to locate itself (pose all zeros)")
    headset.add_argument("--silent", action="store_true",
                         help="send no readings: only the filler packets of a tracker that "
                              "sees no eyes")
    headset.add_argument("--drop-every", type=float, default=None, metavar="SECONDS",
                         help="close the client's connection this often, as a Wi-Fi loss does")
    faults = sub.add_parser(
        "faults", parents=[_common("out/faults")], formatter_class=formatter,
        help="the fault campaign: every injected fault in every setting, against the limits",
        description="Runs each fault of the campaign (ortho_drake/study/fault_campaign.py) in the "
                    "robot, human and shared settings, prints and writes (OUT/faults.csv) "
                    "the table of depth, lateral deviation, time to stop, finished and the "
                    "rules fired, with pass/fail; exits 1 if any row fails.")
    faults.add_argument("--only", default=None,
                        help="comma-separated campaign faults to run (default: all)")
    faults.add_argument("--settings", default="robot,human,shared",
                        help="comma-separated settings (default: robot,human,shared)")
    faults.add_argument("--workers", type=_at_least_one, default=None,
                        help="parallel worker processes (default: one per core)")
    faults.add_argument("--start", type=float, default=20.0,
                        help="simulated time at which the faults begin, s (default 20: mid-hole)")
    sub.add_parser("patient", parents=[_common("out/patient")], formatter_class=formatter,
                   help="check the scenario's patient: CT, plan, registration",
                   description="Loads the scenario's CT and checks its plan (the smallest "
                               "clearance between the drill and the outer cortex), reports "
                               "the fiducial registration error, and writes into --out the "
                               "bone surface (bone_surface.stl, in the CT's frame, m) and, for "
                               "the built-in phantom, its volume (phantom.nii.gz).")
    sub.add_parser("reset", parents=[_common("out")], formatter_class=formatter,
                   help="clear a hardware run's latched safe state",
                   description="Sends the operator's reset to a running hardware trial (on the "
                               "scenario's hardware.operator channel): the safety supervisor "
                               "clears the faults whose cause is gone, and the arm may move "
                               "again.")
    home = sub.add_parser(
        "home", parents=[_common("out")], formatter_class=formatter,
        help="move the real arm to the trial's start configuration q0",
        description="Checks the UR5's driver (status, clock, robot mode) and moves the arm to "
                    "q0, the configuration with the drill tip at the plan's entry point that "
                    "a hardware trial starts from: speedj, slowly (hardware.ur5.home_speed, "
                    "safety.tool_speed_limit), stopping on any fault.")
    home.add_argument("--dry-run", action="store_true",
                      help="print q0 and move nothing")
    calibrate = sub.add_parser(
        "ft-calibrate", parents=[_common("out")], formatter_class=formatter,
        help="identify the F/T sensor's offset and the tool's mass and centre of mass",
        description="Retracts the drill along the plan from q0, holds the wrist still in a "
                    "few poses (or those of --poses), averages the Net F/T box's readings, "
                    "fits the sensor's offset and the tool's mass and centre of mass by least "
                    "squares, returns to q0 and writes OUT/ft_calibration.yaml; the scenario's "
                    "tool.calibration then names that file.")
    calibrate.add_argument("--poses", type=Path, default=None,
                           help="YAML list of joint configurations (6 angles, rad) to read at "
                                "instead of the default poses")
    sub.add_parser(
        "export-ar-scene", parents=[_common("out/ar_scene")], formatter_class=formatter,
        help="write the AR vertebra for the HoloLens 2's Unity app (glTF and OBJ)",
        description="Writes the trial's AR vertebra (the CT's bone surface or the stylised "
                    "one, at the AR scale, registered to the handle) in the headset's world "
                    "(hardware.gaze: !Hl2ssGazeDriver's p_RA, rpy_RA), for a Unity glTF "
                    "importer: OUT/vertebra.glb, OUT/vertebra.obj and OUT/ar_scene.json (the "
                    "entry point and target in Unity's world). hl2ss's remote scene, which "
                    "draws the drill, path and target, cannot send a mesh.")
    register = sub.add_parser(
        "register-headset", parents=[_common("out")], formatter_class=formatter,
        help="register the HoloLens 2's world to the room by touching the haptic handle",
        description="At each of several handle positions, the wearer touches the handle with "
                    "the index fingertip and holds still; the fingertip's position in the "
                    "headset's world (hl2ss spatial input) is paired with the handle's in the "
                    "room, and the rigid transform between the two (least squares) is printed "
                    "as the hardware.gaze fields p_RA and rpy_RA, with its FRE, and written to "
                    "OUT/headset_registration.yaml.")
    register.add_argument("--handle-positions", type=Path, default=None,
                          help="CSV of handle positions x, y, z (m, haptic task frame T_h) to "
                               "bring the handle to, one per point (default: read the omega.3 "
                               "through its SDK at each point; needs hardware.omega: "
                               "!OmegaSdkDriver)")
    register.add_argument("--points", type=int, default=6,
                          help="points to take when the handle is read from the device "
                               "(default 6, at least 4)")
    register.add_argument("--hand", choices=("right", "left"), default="right",
                          help="the hand whose index fingertip touches the handle (right)")
    register.add_argument("--hold", type=float, default=1.0,
                          help="s the fingertip is held still and averaged at each point (1)")
    return parser


def _at_least_one(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: must be at least 1")
    return value


def _where_trials_run(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=_at_least_one, default=None,
                        help="worker processes of the local Dask cluster (default: one per "
                             "core; 1: in this process)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run the trials on the Dask scheduler at ADDRESS (e.g. "
                             "tcp://10.0.0.5:8786; default: $DASK_SCHEDULER_ADDRESS, else a "
                             "local cluster)")
    parser.add_argument("--fresh", action="store_true",
                        help="run every trial again (default: skip the trials already in "
                             "OUT/trials.csv)")


# ---------------------------------------------------------------------------------------------
# Checks made before any simulation


def _scenario(args: argparse.Namespace) -> Scenario:
    from ortho_drake.builders.preflight_checks import preflight

    scenario = load_scenario(args.scenario_file, args.scenario_name, args.scenario_text)
    if getattr(args, "setting", None) is not None:
        scenario.setting = args.setting
        validate(scenario)
    return preflight(scenario)


# The folders _writable_dir made in this command: removed again (if still empty) when the
# command ends in a refusal, so a mistake leaves nothing behind.
_MADE: list[Path] = []


def _writable_dir(path: Path, what: str, named: Path | None = None) -> None:
    """Creates the folder ``path`` if needed and checks a file can be written in it; errors
    name ``what`` and ``named`` (the path the user gave, default ``path``)."""
    named = path if named is None else named
    for folder in (path, *path.parents):
        if folder.exists() and not folder.is_dir():
            raise UsageError(f"{what} {str(named)!r}: {str(folder)!r} is a file, not a folder")
    try:
        missing = [folder for folder in (path, *path.parents) if not folder.exists()]
        path.mkdir(parents=True, exist_ok=True)
        _MADE.extend(missing)
        probe = path / ".ortho_drake_write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise UsageError(f"{what} {str(named)!r}: cannot write in {str(path)!r}: "
                         f"{e.strerror or e}") from None


def _writable_file(path: Path, what: str) -> None:
    """Checks the file ``path`` can be written (creating its folder if needed)."""
    if path.is_dir():
        raise UsageError(f"{what} {str(path)!r} is a folder, not a file")
    _writable_dir(path.parent, what, path)


def _check_outputs(args: argparse.Namespace) -> None:
    """Everything the run will write is writable: ``--graphviz``, ``--record`` (where the
    command has it) and, unless only the wiring is written, ``--out``."""
    if args.graphviz is not None:
        _writable_file(args.graphviz, "--graphviz")
    if getattr(args, "record", None) is not None:
        _writable_file(args.record, "--record")
    if args.graphviz is None or args.run:
        _writable_dir(args.out, "--out")


def _write_wiring(args: argparse.Namespace, dot: Callable[[], str]) -> bool:
    """With ``--graphviz``, writes the wiring ``dot()`` gives there; True if the command stops
    there (no ``--run``)."""
    if args.graphviz is None:
        return False
    args.graphviz.write_text(dot())
    print(f"wiring: {args.graphviz}")
    return not args.run


def _check_gaze_use(scenario: Scenario, interactive: bool) -> None:
    """A recording given to a run that does not read the gaze is refused; one shorter than the
    run is warned about."""
    if not scenario.gaze_replay:
        return
    if scenario.setting != "shared" and not interactive:
        raise UsageError(f"gaze_replay = {scenario.gaze_replay!r} is given but setting = "
                         f"{scenario.setting!r} does not use the gaze (only 'shared' does): "
                         "use --setting shared, or drop gaze_replay")
    from ortho_drake.systems.station.gaze_replay import (
        coverage_error,
        coverage_warning,
        load_gaze_csv,
    )

    samples = load_gaze_csv(scenario.gaze_replay)
    protocol = scenario.protocol
    timed = protocol.distraction_onset == "time" and protocol.distraction_duration > 0
    error = coverage_error(samples, protocol.duration, protocol.distraction_start
                           + protocol.distraction_duration if timed else None)
    if error:
        raise UsageError(f"gaze_replay = {scenario.gaze_replay!r}: {error}")
    warning = coverage_warning(samples, protocol.duration, scenario.eye_tracker.rate)
    if warning:
        print(f"ortho-drake: warning: {warning}", file=sys.stderr)


def _print_summary(title: str, summary: dict) -> None:
    print(title)
    for key, value in summary.items():
        print(f"  {key:28s} {value: .6g}")


# ---------------------------------------------------------------------------------------------
# Commands


def _simulate(args: argparse.Namespace) -> int:
    from ortho_drake.analysis.metrics import trial_summary
    from ortho_drake.builders.trial import build_trial, run_trial
    from ortho_drake.study.progress import bar, wanted

    scenario = _scenario(args)
    _check_gaze_use(scenario, args.meshcat)
    _check_outputs(args)
    if _write_wiring(args, lambda: build_trial(scenario).diagram.GetGraphvizString(max_depth=2)):
        return 0
    with bar(scenario.protocol.duration, "simulated", "s",
             wanted(args.quiet) and not args.meshcat) as shown:
        def progress(t: float) -> None:
            shown.update(t - shown.n)

        if args.meshcat or args.record is not None:
            summary = trial_summary(_simulate_with_meshcat(args, scenario, progress))
        elif scenario.hardware.any_real():
            summary = _hardware_trial(args, scenario, progress)
        else:
            _, summary = run_trial(scenario, args.out, progress=progress)
    _print_summary(f"drilling trial, setting = {scenario.setting}, seed = {scenario.seed}",
                   summary)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"logs: {args.out / 'trial.npz'}")
    return 0


def _simulate_with_meshcat(args: argparse.Namespace, scenario: Scenario, progress) -> dict:
    """The trial drawn in Meshcat (live with ``--meshcat``, recorded with ``--record``);
    writes and returns its logs."""
    from ortho_drake.builders.logs import write_npz
    from ortho_drake.study.replay import local_meshcat, simulate_with_meshcat

    stop = None
    if args.meshcat:
        from ortho_drake.visual.meshcat_controls import MeshcatDistraction

        # Live: the usual port from 7000, a URL to open.
        meshcat = local_meshcat(port=None)
        scenario.simulator.target_realtime_rate = 1.0
        print(f"Meshcat: {meshcat.web_url()}\n  you are the surgeon: the slider pushes the "
              f"handle, \"{MeshcatDistraction.START}\" / \"{MeshcatDistraction.END}\" "
              "replace the protocol's distraction, \"setting: ...\" switches w's source, "
              "Stop ends the run")
        meshcat.AddButton("Stop")

        def stop():
            return meshcat.GetButtonClicks("Stop") > 0
    else:
        # A recording only: any free port, and no "listening at" line for a page nobody opens.
        drake_log = logging.getLogger("drake")
        level = drake_log.level
        drake_log.setLevel(logging.WARNING)
        try:
            meshcat = local_meshcat(port=0)
        finally:
            drake_log.setLevel(level)
    logs = simulate_with_meshcat(scenario, meshcat, args.record, args.meshcat, stop,
                                 None if args.meshcat else progress)
    if args.record is not None:
        print(f"replay: {args.record}")
    write_npz(args.out / "trial.npz", logs)
    return logs


def _haptic_demo(args: argparse.Namespace) -> int:
    from ortho_drake.builders.haptic_demo import build_haptic_demo, run_haptic_demo

    scenario = _scenario(args)
    if scenario.gaze_replay:
        raise UsageError(f"gaze_replay = {scenario.gaze_replay!r}: the haptic demo has no "
                         "gaze (w follows the setting's schedule); drop gaze_replay")
    _check_outputs(args)
    if _write_wiring(args, lambda: build_haptic_demo(scenario).diagram.GetGraphvizString()):
        return 0
    summary = run_haptic_demo(scenario, args.out)
    _print_summary(f"haptic demo, setting = {scenario.setting}, seed = {scenario.seed}", summary)
    (args.out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"logs: {args.out / 'haptic_demo.npz'}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from ortho_drake.study.progress import wanted
    from ortho_drake.study.study import format_table, parse_replay, replay_path, run_study

    scenario = _scenario(args)
    if args.replay is not None:
        parse_replay(args.replay, args.participants)
    _writable_dir(args.out, "--out")
    if scenario.gaze_replay:
        print(f"ortho-drake: note: every shared trial replays {scenario.gaze_replay!r} instead "
              "of the participants' simulated gaze", file=sys.stderr)
    summary, batch = run_study(scenario, args.participants, args.out, args.workers,
                               progress=wanted(args.quiet), replay=args.replay,
                               scheduler=args.scheduler, fresh=args.fresh)
    print(format_table(summary))
    _print_batch(batch, args.out)
    print(f"outputs: {args.out}/ (trials.csv, summary.json, fig_metrics.png, fig_overview.png, "
          "trials/*.npz)")
    if args.replay is not None:
        print(f"replay: {replay_path(args.out, *parse_replay(args.replay, args.participants))}")
    return 0


def _print_batch(batch, out: Path) -> None:
    print(f"trials: {len(batch.rows)} ({batch.ran} run now, {batch.skipped} already in "
          f"{out / 'trials.csv'})")


def _sweep(args: argparse.Namespace) -> int:
    from ortho_drake.study.progress import wanted
    from ortho_drake.study.sweep import format_sweep, load_spec, run_sweep

    scenario = _scenario(args)
    settings = (tuple(n.strip() for n in args.settings.split(",")) if args.settings is not None
                else None)
    spec = load_spec(args.spec, args.vary, args.participants, settings)
    _writable_dir(args.out, "--out")
    summary, batch = run_sweep(scenario, spec, args.out, args.workers, args.scheduler,
                               progress=wanted(args.quiet), fresh=args.fresh)
    print(format_sweep(summary))
    _print_batch(batch, args.out)
    print(f"outputs: {args.out}/ (trials.csv, sweep_summary.json, fig_sweep_*.png, "
          "trials/*.npz)")
    return 0


def _faults(args: argparse.Namespace) -> int:
    from ortho_drake.study.fault_campaign import format_campaign, run_campaign
    from ortho_drake.study.progress import wanted

    scenario = _scenario(args)
    only = tuple(n.strip() for n in args.only.split(",")) if args.only else None
    settings = tuple(n.strip() for n in args.settings.split(","))
    _writable_dir(args.out, "--out")
    if not 0.0 <= args.start < scenario.protocol.duration:
        raise UsageError(f"--start = {args.start}: must be in [0, protocol.duration = "
                         f"{scenario.protocol.duration}) s")
    rows = run_campaign(scenario, args.out, only, settings, args.workers, args.start,
                        progress=wanted(args.quiet))
    print(format_campaign(rows))
    print(f"outputs: {args.out}/ (faults.csv, trials/*.npz)")
    return 0 if all(r["pass"] for r in rows) else 1


def _check_duration(args: argparse.Namespace) -> None:
    """An emulator's ``--duration``: none (until interrupted) or more than 0 s."""
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration = {args.duration}: must be > 0")


def _emulate_headset(args: argparse.Namespace) -> int:
    import dataclasses
    import signal
    import threading
    import time

    from ortho_drake.builders.attention_pipeline import run_gaze_only
    from ortho_drake.config.resources import EXAMPLE_GAZE
    from ortho_drake.config.scenario import Hl2ssGazeDriver, SimGaze
    from ortho_drake.hardware.hl2ss_eet import room_from_headset_world
    from ortho_drake.hardware.hl2ss_emulator import Hl2ssHeadsetEmulator, recording_source
    from ortho_drake.systems.station.gaze_replay import load_gaze_csv

    scenario = _scenario(args)
    gaze = scenario.hardware.gaze
    if not isinstance(gaze, Hl2ssGazeDriver):
        raise UsageError(f"emulate-headset: hardware.gaze is !{type(gaze).__name__}; the "
                         "stand-in serves hl2ss, so set hardware: {gaze: !Hl2ssGazeDriver "
                         "{host: 127.0.0.1}} (the trial uses the same)")
    _check_duration(args)
    for name in ("simulated_eyes", "drop_every"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise UsageError(f"emulate-headset: --{name.replace('_', '-')} {value:g}: must be "
                             "> 0 s")
    if args.simulated_eyes is not None:
        if args.recording is not None:
            raise UsageError("emulate-headset: --recording and --simulated-eyes: give one")
        # The participant's eyes as the simulated headset sees them, ahead of serving them.
        eyes = dataclasses.replace(scenario, hardware=dataclasses.replace(
            scenario.hardware, gaze=SimGaze()), gaze_replay=None)
        samples = run_gaze_only(eyes, args.simulated_eyes)["sample"]
        what = f"{args.simulated_eyes:g} s of the simulated participant's eyes"
    else:
        samples = load_gaze_csv(args.recording or scenario.gaze_replay or EXAMPLE_GAZE)
        what = f"{len(samples)} samples"
    try:
        headset = Hl2ssHeadsetEmulator(recording_source(samples, time.time(), loop=True),
                                       room_from_headset_world(gaze), gaze.host, gaze.eet_port,
                                       gaze.rc_port, si_port=gaze.si_port,
                                       rus_port=gaze.rus_port)
    except OSError as e:
        raise UsageError(f"emulate-headset: cannot serve on {gaze.host}:{gaze.eet_port}, "
                         f"{gaze.rc_port}, {gaze.si_port} and {gaze.rus_port}: {e}") from None
    headset.uncalibrated, headset.unlocated = args.uncalibrated, args.unlocated
    headset.silent = args.silent
    print(f"emulating a HoloLens 2 (hl2ss): extended eye tracking on {gaze.host}:"
          f"{gaze.eet_port}, clock on {gaze.rc_port}, spatial input on {gaze.si_port}, remote "
          f"Unity scene on {gaze.rus_port}; {what} in a loop", flush=True)
    if args.drop_every is not None:
        stop = threading.Event()

        def drops() -> None:
            while not stop.wait(args.drop_every):
                headset.drop()

        threading.Thread(target=drops, daemon=True).start()
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())  # a kill ends it as Ctrl-C does
    try:
        done.wait(args.duration)  # None: until interrupted
    except KeyboardInterrupt:
        pass
    finally:
        if args.drop_every is not None:
            stop.set()
        headset.close()
    print(f"served {headset.sessions} eye-tracking sessions; the remote scene got "
          f"{len(headset.display_lists)} display lists, {len(headset.objects)} objects left",
          flush=True)
    return 0


def _emulate(args: argparse.Namespace) -> int:
    import math

    from ortho_drake.builders.emulator import build_emulator
    from ortho_drake.builders.simulation import simulate

    scenario = _scenario(args)
    hardware = scenario.hardware
    if is_simulated(hardware.ur5):
        raise UsageError("emulate: the scenario's hardware.ur5 is the simulated arm; the "
                         "emulator speaks the real devices' messages, so set hardware: {ur5: "
                         "!LcmUr5Driver {...}, ft: !NetFtDriver {...}} (the hardware process "
                         "uses the same)")
    _check_duration(args)
    from ortho_drake.hardware.raw_lcm import check_lcm

    check_lcm(hardware.ur5.lcm_url, "hardware.ur5.lcm_url")
    try:
        diagram = build_emulator(scenario)
    except OSError as e:
        raise UsageError(f"emulate: cannot serve RDT on {hardware.ft.address}:"
                         f"{hardware.ft.port}: {e}") from None
    print(f"emulating: UR5 on {hardware.ur5.lcm_url} ({hardware.ur5.status_channel} out, "
          f"{hardware.ur5.command_channel} in; drake-ur-driver --control_mode="
          f"{scenario.emulator.control_mode} --expire_sec={hardware.ur5.expire_sec:g} "
          f"--command_stop_limit={hardware.ur5.command_stop_limit}), Net F/T RDT on "
          f"{hardware.ft.address}:{hardware.ft.port}", flush=True)
    try:  # paced at real time: the scenario's devices are real (simulation.simulate)
        simulate(diagram, scenario, math.inf if args.duration is None else args.duration)
    except KeyboardInterrupt:
        pass
    return 0


def _reset(args: argparse.Namespace) -> int:
    from ortho_drake.hardware.operator_lcm import send_reset

    scenario = _scenario(args)
    operator = scenario.hardware.operator
    send_reset(operator)
    print(f"reset sent on {operator.channel} ({operator.lcm_url})")
    return 0


def _patient(args: argparse.Namespace) -> int:
    from ortho_drake.patient.ct import write_nifti
    from ortho_drake.patient.patient import bone_layers, patient_ct, surface_V
    from ortho_drake.patient.plan_check import check_plan
    from ortho_drake.patient.registration import register_fiducials

    scenario = _scenario(args)  # loading it reads the CT and checks the plan
    _writable_dir(args.out, "--out")
    p, depth = scenario.patient, scenario.protocol.target_depth
    if p.fiducials_V:
        r = register_fiducials(p.to_V(p.fiducials_V), p.fiducials_W)
        print(f"registration: {len(p.fiducials_V)} fiducials, FRE {r.fre * 1e3:.3f} mm "
              f"(largest residual {r.residuals.max() * 1e3:.3f} mm)")
    ct = patient_ct(p)
    if ct is None:
        print("no CT (patient.ct is empty): the bone is patient.layers, the AR vertebra a "
              "stylised one")
        return 0
    report = check_plan(ct, p.to_V(p.p_VE), p.to_V(p.d_V), depth, p.drill_radius,
                        p.bone_threshold)
    print(f"CT {p.ct}: {' x '.join(map(str, ct.hu.shape))} voxels of "
          f"{' x '.join(f'{v * 1e3:.3g}' for v in ct.spacing)} mm")
    print(f"plan: {depth * 1e3:.1f} mm with a {p.drill_radius * 2e3:.3g} mm drill; smallest "
          f"clearance to the outer cortex {report.clearance * 1e3:.2f} mm, "
          f"{report.depth * 1e3:.1f} mm along the plan")
    layers = bone_layers(p, depth)
    names = sorted({layer.name for layer in layers})
    print(f"bone along the plan: {sum(x.thickness for x in layers) * 1e3:.1f} mm ("
          + ", ".join(f"{n} {sum(x.thickness for x in layers if x.name == n) * 1e3:.1f} mm"
                      for n in names) + ")")
    mesh = surface_V(p)
    mesh.export(args.out / "bone_surface.stl")
    print(f"bone surface: {len(mesh.faces)} triangles, closed: {mesh.is_watertight} -> "
          f"{args.out / 'bone_surface.stl'}")
    if p.ct == "phantom":
        print(f"volume: {write_nifti(ct, args.out / 'phantom.nii.gz')}")
    return 0


def _hardware_arm(scenario: Scenario, command: str):
    """A link to the scenario's real UR5 (HardwareError unless hardware.ur5 is a driver's)."""
    from pydrake.lcm import DrakeLcm

    from ortho_drake.hardware.raw_lcm import check_lcm
    from ortho_drake.hardware.ur5_link import HardwareError, Ur5Link

    if is_simulated(scenario.hardware.ur5):
        raise HardwareError(f"{command}: hardware.ur5 is the simulated arm: set hardware: "
                            "{ur5: !LcmUr5Driver {...}, ft: !NetFtDriver {...}} to reach the arm")
    check_lcm(scenario.hardware.ur5.lcm_url, "hardware.ur5.lcm_url")
    return Ur5Link(scenario, DrakeLcm(scenario.hardware.ur5.lcm_url))


def _home(args: argparse.Namespace) -> int:
    from ortho_drake.hardware.ur5_link import check_clock
    from ortho_drake.models.ur5 import JOINT_NAMES
    from ortho_drake.patient.geometry import task_geometry

    scenario = _scenario(args)
    q0 = task_geometry(scenario).q0
    print("q0 (rad): " + ", ".join(f"{n} {q:.6f}" for n, q in zip(JOINT_NAMES, q0,
                                                                   strict=True)))
    if args.dry_run:
        return 0
    link = _hardware_arm(scenario, "home")
    link.wait_for_status()
    check_clock(link)
    print(f"homing from {link.q.round(4).tolist()} at up to "
          f"{scenario.hardware.ur5.home_speed:g} rad/s", flush=True)
    link.move_to(q0)
    error = abs(link.q - q0).max()
    print(f"at q0: largest joint error {error:.5f} rad "
          f"(tolerance {scenario.hardware.ur5.home_tolerance:g} rad)")
    return 0


def _ft_calibrate(args: argparse.Namespace) -> int:
    import numpy as np
    import yaml

    from ortho_drake.config.tool import tool_parameters
    from ortho_drake.hardware.ft_calibration import NetFtReader, calibrate
    from ortho_drake.hardware.ur5_link import check_clock, check_home
    from ortho_drake.patient.geometry import task_geometry

    scenario = _scenario(args)
    poses = None
    if args.poses is not None:
        try:
            poses = [np.asarray(q, float) for q in yaml.safe_load(args.poses.read_text())]
        except (OSError, yaml.YAMLError, TypeError, ValueError, UnicodeDecodeError) as e:
            raise UsageError(f"--poses {str(args.poses)!r}: not a YAML list of joint "
                             f"configurations ({type(e).__name__})") from None
        if not poses or any(q.shape != (6,) or not np.all(np.isfinite(q)) for q in poses):
            raise UsageError(f"--poses {str(args.poses)!r}: each pose must be 6 finite joint "
                             "angles, rad")
    _writable_dir(args.out, "--out")
    geometry = task_geometry(scenario)
    link = _hardware_arm(scenario, "ft-calibrate")
    link.wait_for_status()
    check_clock(link)
    check_home(link, geometry.q0)
    result = calibrate(link, NetFtReader(scenario.hardware.ft), geometry.q0, geometry.X_WT,
                       tool_parameters(scenario.tool).R_FS, poses)
    path = args.out / "ft_calibration.yaml"
    result.write(path)
    print(f"tool mass {result.mass:.4f} kg, centre of mass {np.round(result.com_S, 4).tolist()} "
          f"m, offset {np.round(result.offset_S, 4).tolist()} (N, N*m); residual "
          f"{result.residual_N:.4f} N, {result.residual_Nm:.5f} N*m")
    print(f"calibration: {path} (scenario: tool: {{calibration: {path}}})")
    return 0


def _export_ar_scene(args: argparse.Namespace) -> int:
    from ortho_drake.visual.ar_scene_export import export_ar_scene

    scenario = _scenario(args)
    _writable_dir(args.out, "--out")
    for path in export_ar_scene(scenario, args.out):
        print(f"written: {path}")
    return 0


def _register_headset(args: argparse.Namespace) -> int:
    import numpy as np
    from pydrake.math import RollPitchYaw

    from ortho_drake.config.scenario import Hl2ssGazeDriver, OmegaSdkDriver
    from ortho_drake.hardware.headset_registration import (
        check_point_count,
        load_handle_positions,
        register_headset,
        scenario_lines,
    )
    from ortho_drake.hardware.hl2ss_si import read_fingertip
    from ortho_drake.hardware.omega_sdk import ForceDimensionDevice, read_handle
    from ortho_drake.patient.geometry import haptic_task_frame

    scenario = _scenario(args)
    gaze, omega = scenario.hardware.gaze, scenario.hardware.omega
    if not isinstance(gaze, Hl2ssGazeDriver):
        raise UsageError(f"register-headset: hardware.gaze is !{type(gaze).__name__}; the "
                         "fingertips come from the HoloLens 2 through hl2ss, so set hardware: "
                         "{gaze: !Hl2ssGazeDriver {host: ...}}")
    if not args.hold > 0:
        raise UsageError(f"register-headset: --hold {args.hold:g}: must be > 0 s")
    device = None
    if args.handle_positions is not None:
        targets = load_handle_positions(args.handle_positions)
        count = len(targets)
    elif isinstance(omega, OmegaSdkDriver):
        targets, count = None, args.points
    else:
        raise UsageError("register-headset: give --handle-positions FILE (where to bring the "
                         "handle), or set hardware.omega: !OmegaSdkDriver to read it from the "
                         "omega.3")
    check_point_count(count)  # before the wearer touches anything
    _writable_dir(args.out, "--out")
    _, X_RTh = haptic_task_frame(scenario)
    handle_R, fingertips = [], []
    try:
        if targets is None:
            device = ForceDimensionDevice()
            device.open()
            R_HD = RollPitchYaw(omega.rpy_HD).ToRotationMatrix().matrix()
            p_HTo = np.asarray(scenario.device.p_HTo, float)
        for i in range(count):
            where = ("somewhere new (spread the points over the workspace)" if targets is None
                     else f"to ({', '.join(f'{1e3 * v:.0f}' for v in targets[i])}) mm in T_h")
            input(f"point {i + 1} of {count}: move the handle {where}, touch its top with your "
                  f"{args.hand} index fingertip, hold still and press Enter ")
            tip_A, spread, readings = read_fingertip(gaze.host, gaze.si_port, args.hand,
                                                     args.hold, gaze.connect_timeout)
            x_Th = targets[i] if targets is not None else read_handle(device, R_HD, p_HTo)[0]
            handle_R.append(X_RTh @ x_Th)
            fingertips.append(tip_A)
            print(f"  fingertip at {np.round(1e3 * tip_A, 1).tolist()} mm in the headset's "
                  f"world, {readings} readings, spread {1e3 * spread:.1f} mm", flush=True)
    finally:
        if device is not None:
            device.close()
    registration = register_headset(handle_R, fingertips)
    lines = scenario_lines(registration.X_WV)
    print(f"FRE {1e3 * registration.fre:.1f} mm over {count} points (each: "
          f"{', '.join(f'{1e3 * r:.1f}' for r in registration.residuals)} mm)")
    print("hardware.gaze fields (the headset's world in the room):")
    print(lines, end="")
    path = args.out / "headset_registration.yaml"
    path.write_text(lines)
    print(f"written: {path}")
    return 0


def _hardware_trial(args: argparse.Namespace, scenario: Scenario, progress) -> dict:
    """A trial with real devices, in the order that keeps its commands at 125 Hz from the
    first: every compiled step warmed up on a simulated copy, the Diagram built, the arm's
    start-up check (hardware/ur5_link.py: the driver executes our commands, the arm is at q0),
    then the run at once."""
    from ortho_drake.analysis.metrics import trial_summary
    from ortho_drake.builders.logs import write_npz
    from ortho_drake.builders.trial import build_trial, simulate_trial, warm_up
    from ortho_drake.hardware.omega_sdk import load_sdk
    from ortho_drake.hardware.raw_lcm import check_lcm
    from ortho_drake.hardware.ur5_link import startup_check

    hardware = scenario.hardware
    for name, device in (("ur5", hardware.ur5), ("gaze", hardware.gaze)):
        if hasattr(device, "lcm_url"):
            check_lcm(device.lcm_url, f"hardware.{name}.lcm_url")
    check_lcm(hardware.operator.lcm_url, "hardware.operator.lcm_url")
    if isinstance(hardware.omega, OmegaSdkDriver):
        load_sdk()  # before the warm-up: a missing SDK is said before anything runs
    warm_up(scenario)
    trial = build_trial(scenario)
    try:  # the headset's overlay is drawn from the build on: removed however the run ends
        if not is_simulated(scenario.hardware.ur5):
            startup_check(_hardware_arm(scenario, "simulate"), trial.station.geometry.q0)
        logs = simulate_trial(trial, scenario, progress=progress)
    finally:
        trial.close()  # the headset's links end; its AR overlay is removed
    write_npz(args.out / "trial.npz", logs)
    for line in _safety_report(logs):
        print(f"safety: {line}")
    return trial_summary(logs)


def _safety_report(logs: dict) -> list[str]:
    """What latched during a hardware run, when, and every Net F/T status word the box sent,
    bit by bit (hardware/netft_rdt.py)."""
    import numpy as np

    from ortho_drake.analysis.metrics import latched
    from ortho_drake.hardware.netft_rdt import describe_status

    t = logs["t"]
    lines = [f"{name} from {at:.3f} s" for name, at in latched(logs).items()]
    for i, what in ((3, "the HoloLens 2's eye calibration was not valid (run its eye "
                        "calibration for this wearer)"),
                    (4, "the HoloLens 2 could not locate itself (tracking lost)")):
        on = np.flatnonzero(logs["gaze_status"][:, i] > 0.5) if "gaze_status" in logs else []
        if len(on):
            lines.append(f"gaze: {what} from {t[on[0]]:.3f} s: its samples were invalid")
    words = logs["ft_status"][:, 1]
    for word in np.unique(words[np.isfinite(words) & (words != 0)]):
        first = t[np.argmax(words == word)]
        lines.append(f"Net F/T status word 0x{int(word):08x} from {first:.3f} s: "
                     + "; ".join(describe_status(int(word))))
    return lines


COMMANDS = {"simulate": _simulate, "haptic-demo": _haptic_demo, "study": _study,
            "sweep": _sweep, "faults": _faults, "emulate": _emulate,
            "emulate-headset": _emulate_headset, "reset": _reset,
            "patient": _patient, "home": _home, "ft-calibrate": _ft_calibrate,
            "register-headset": _register_headset, "export-ar-scene": _export_ar_scene}


def _unrecognized(parser: argparse.ArgumentParser, command: str, extra: list[str]) -> str:
    """argparse's "unrecognized arguments" message, with, for each unknown option, the
    commands that take it or the command's options spelled like it."""
    # argparse has no public listing of a parser's options; its _actions is what it prints.
    commands = next(a for a in parser._actions
                    if isinstance(a, argparse._SubParsersAction)).choices
    takes = {name: {o: a.option_strings[0] for a in sub._actions for o in a.option_strings}
             for name, sub in commands.items()}
    hints = []
    for word in (w.split("=", 1)[0] for w in extra if w.startswith("-")):
        elsewhere = [name for name, options in takes.items() if word in options]
        close = list(dict.fromkeys(  # an option's first spelling, once
            takes[command][o] for o in difflib.get_close_matches(
                word, sorted(takes[command]), n=3, cutoff=0.75)))
        if word in takes[command]:  # given before the command, where only --version is
            hints.append(f"{word} is an option of {command}: it goes after the command "
                         f"(ortho-drake {command} {word} ...)")
        elif elsewhere:
            hints.append(f"{command} has no {word}; it is an option of {', '.join(elsewhere)}")
        elif close:
            hints.append(f"{command} has no {word}; did you mean {' or '.join(close)}?")
        else:
            hints.append(f"{command} has no {word} (ortho-drake {command} --help lists its "
                         "options)")
    return f"unrecognized arguments: {' '.join(extra)}" + "".join(f"\n  {h}" for h in hints)


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        parser.error(_unrecognized(parser, args.command, extra))
    _MADE.clear()
    try:
        return COMMANDS[args.command](args)
    except _user_errors() as e:
        _remove_made()
        if args.debug:
            traceback.print_exc()
        kind = "scenario error: " if isinstance(e, ScenarioError) else ""
        print(f"ortho-drake: {kind}{e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C: one line, and the shell's code for SIGINT
        print(f"ortho-drake: {e or 'interrupted'}", file=sys.stderr)
        return 130


def _remove_made() -> None:
    """Removes the folders this command made, and the empty folders inside them, if they hold
    no file; deepest first."""
    for folder in sorted(set(_MADE), key=lambda p: len(p.parts), reverse=True):
        for inner, _, _ in sorted(os.walk(folder, topdown=False), key=lambda w: -len(w[0])):
            with contextlib.suppress(OSError):  # not empty: it holds a file, keep it
                os.rmdir(inner)
    _MADE.clear()


if __name__ == "__main__":
    sys.exit(main())
