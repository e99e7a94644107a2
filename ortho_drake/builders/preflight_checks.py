"""The checks of a scenario against the world it names, before anything is built or run.

``config.scenario.validate`` checks each field and the rules between fields; this checks what
needs more than the scenario: the fiducials' registration (they must determine a rigid
transform), the CT (it loads, and the plan stays in its bone: ``patient/plan_check.py``), a
far-cortex fault's depth against the bone's entry cortex, the gaze recording (it parses, and its
time range covers the run), and, for a run with real devices, that the operating system gives
the loop the real-time priority the scenario asks for (refused here, before the arm is sent
anything, rather than when the run starts). The command line and the study, sweep and campaign
entry points call it once per scenario; a script that builds a trial from its own scenario
calls it too, to get these errors as a ``ScenarioError`` naming the field.
"""

from __future__ import annotations

from ortho_drake.builders.faults import entry_cortex
from ortho_drake.config.scenario import Scenario, ScenarioError, check_depth_in_bone
from ortho_drake.framework.realtime_scheduling import RealtimePriorityError, realtime_priority
from ortho_drake.patient.patient import PatientError, bone_layers
from ortho_drake.patient.registration import RegistrationError, register_fiducials
from ortho_drake.systems.station.gaze_replay import GazeCsvError, load_gaze_csv


def preflight(s: Scenario) -> Scenario:
    """Checks ``s`` against its world; raises ScenarioError naming the field, the value and
    what is wrong with it. Returns ``s``."""
    p = s.patient
    if p.fiducials_V or p.fiducials_W:
        try:
            register_fiducials(p.to_V(p.fiducials_V), p.fiducials_W)
        except RegistrationError as e:
            raise ScenarioError(f"patient: {e}") from None
    layers = p.layers
    if p.ct:
        try:
            layers = bone_layers(p, s.protocol.target_depth)
        except PatientError as e:
            raise ScenarioError(f"patient.ct = {p.ct!r}: {e}") from None
        check_depth_in_bone(s, layers)
    for i, fault in enumerate(s.faults):
        if fault.kind == "far_cortex":
            first = entry_cortex(layers)[0]  # the bone along the plan, read once above
            if not first < fault.size < s.protocol.target_depth:
                raise ScenarioError(
                    f"faults[{i}].size = {fault.size!r} m: the far cortex must end past the "
                    f"entry cortex ({first} m) and before the planned depth "
                    f"(protocol.target_depth = {s.protocol.target_depth} m)")
    if s.gaze_replay:
        try:
            load_gaze_csv(s.gaze_replay)
        except GazeCsvError as e:
            raise ScenarioError(f"gaze_replay = {s.gaze_replay!r}: {e}") from None
    if s.hardware.any_real():
        try:
            with realtime_priority(s.hardware.realtime_priority):
                pass
        except RealtimePriorityError as e:
            raise ScenarioError(str(e)) from None
    return s
