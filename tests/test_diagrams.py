"""The scripts in diagrams/ run as a user runs them (their own process, from the repository)
and what they print holds the physics and the control they show."""

from __future__ import annotations

import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> dict:
    result = subprocess.run([sys.executable, str(ROOT / "diagrams" / script), *args],
                            capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def printed() -> dict:
    with ThreadPoolExecutor(2) as pool:
        drill = pool.submit(_run, "drill_one_hole.py", "--duration", "6")
        gaze = pool.submit(_run, "gaze_to_w.py")
        return {"drill": drill.result(), "gaze": gaze.result()}


def test_the_drill_follows_the_handle_through_the_affine_map(printed):
    """Full robot control: the device drives itself down the axis; the drill, in the bone by
    6 s, moves at the handle's speed over k_scale (eq. 3) with the bone pushing back."""
    d = printed["drill"]
    assert d["handle_speed_m_per_s"] > 0.5 * d["v_drill_m_per_s"]
    assert d["drill_speed_m_per_s"] == pytest.approx(d["handle_speed_m_per_s"] / d["k_scale"],
                                                     rel=0.05)
    assert 0.001 < d["depth_m"] < 6.0 * d["handle_speed_m_per_s"] / d["k_scale"]
    assert d["thrust_N"] > 1.0


def test_w_follows_the_surgeons_attention_through_a_distraction(printed):
    """Attending, α and w are high; in the last second of the distraction both are low; after
    it they come back (eqs. 1 and 2)."""
    g = printed["gaze"]
    assert g["alpha_before"] > 0.6 and g["w_before"] > 0.6
    assert g["alpha_distracted"] < 0.2 and g["w_distracted"] < 0.2
    assert g["alpha_after"] > 0.6 and g["w_after"] > 0.6


def test_every_script_in_diagrams_is_run_here():
    scripts = {p.name for p in (ROOT / "diagrams").glob("*.py")}
    assert scripts == {"drill_one_hole.py", "gaze_to_w.py"}
