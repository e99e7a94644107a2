"""The planned hole against the CT (ortho_drake/patient/plan_check.py), on the lumbar phantom."""

import math
import re

import numpy as np
import pytest

from ortho_drake.patient import phantom
from ortho_drake.patient.plan_check import PlanError, check_plan

RADIUS = 1.25e-3  # a 2.5 mm pilot drill
THRESHOLD = 150.0


@pytest.fixture(scope="module")
def ct():
    return phantom.lumbar_phantom()


def _turned(d, degrees):
    a = math.radians(degrees)  # about V's z (superior): in the axial plane
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0],
                     [0, 0, 1]]) @ d


def test_default_plan_stays_inside_the_pedicle_with_the_clearance_its_width_leaves(ct):
    entry, d = phantom.default_plan()
    r = check_plan(ct, entry, d, 0.03, RADIUS, THRESHOLD)
    # 9 mm wide pedicle, the drill on its axis: 4.5 - 1.25 mm to its walls, less where the
    # canal's curve comes close (and within the scanner blur, 0.5 mm).
    assert 2.5e-3 < r.clearance < 4.5e-3 - RADIUS + 0.5e-3
    assert 0.005 < r.depth < 0.025  # the isthmus region, not the entry
    np.testing.assert_allclose(r.point_V, entry + r.depth * d, atol=1e-12)


@pytest.mark.parametrize("degrees, side", [(10.0, "lateral"), (-10.0, "medial")])
def test_plans_through_the_pedicle_wall_are_rejected_with_where(ct, degrees, side):
    entry, d = phantom.default_plan()
    with pytest.raises(PlanError, match=r"the drill breaches the cortex: its edge leaves the bone "
                                        r"(\d+\.\d) mm along the plan, its axis "
                                        r"(\d+\.\d mm|stays in the bone to the target); "
                                        r"the wall comes .* mm into the drill's radius 1.25 mm at "
                                        r"\(.*\) mm in V") as e:
        check_plan(ct, entry, _turned(d, degrees), 0.03, RADIUS, THRESHOLD)
    edge, axis = re.search(r"bone (\d+\.\d) mm along the plan, its axis (\d+\.\d)?",
                           str(e.value)).groups()
    # Where the turned drill meets the wall, past the entry: its edge first, its axis later
    # (if at all: the lateral one grazes the wall).
    assert 10.0 < float(edge) < float(axis or 30.0) <= 30.0
    # A smaller turn, or a thinner drill than the margin, passes.
    check_plan(ct, entry, _turned(d, degrees / 4), 0.03, RADIUS, THRESHOLD)


def test_plans_outside_the_volume_or_never_in_bone_are_rejected(ct):
    entry, d = phantom.default_plan()
    with pytest.raises(PlanError, match=r"the plan's target point \(.*\) mm in V is outside the CT "
                                        r"volume \(corners \(-48.0, -72.0, -18.0\) and "):
        check_plan(ct, entry, d, 0.2, RADIUS, THRESHOLD)
    with pytest.raises(PlanError, match=r"the plan's entry point \(0.0, 0.0, 100.0\) mm in V is "
                                        "outside the CT volume"):
        check_plan(ct, [0.0, 0.0, 0.1], d, 0.03, RADIUS, THRESHOLD)
    with pytest.raises(PlanError, match=r"never inside the bone along the plan"):
        check_plan(ct, entry - 0.005 * d, -d, 0.01, RADIUS, THRESHOLD)  # away from the bone
