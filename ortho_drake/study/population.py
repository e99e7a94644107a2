"""Virtual participants for the simulated user study.

``participant(scenario, i)`` returns participant i's scenario: the base scenario with the hand
and gaze parameters drawn from ``scenario.population`` (truncated normals) by a generator
seeded with (scenario.seed, i), so a participant is the same in every run and independent of
how many participants the study has.

Where the spreads come from (means are the default participant; the spreads are our
assumptions, chosen to span what the cited ranges allow):
- preferred feed: pilot holes are drilled by hand at roughly 0.3-1 mm/s of drill feed; at
  k_scale = 3 that is 0.9-3 mm/s of handle, mean 1.5 mm/s (0.5 mm/s of drill).
- grip stiffness of a light precision grip, 100-600 N/m (hand/arm impedance studies report
  a few hundred N/m at low co-contraction).
- visual reaction delay 120-350 ms (simple visual reaction times ~200 ms).
- push force limit: comfortable sustained fingertip/hand push up to about 12 N (the omega.3's
  ceiling), mean 10 N.
- physiological tremor 8-12 Hz of 0.01-0.12 N RMS at the hand.
- median fixation 200-600 ms (fixations ~150-400 ms in free viewing; longer when monitoring a
  slow task), off-task glances 0-0.2 per s, and how fully a participant disengages to the
  mental arithmetic: 75-100 % of fixations on the display.
"""

from __future__ import annotations

import copy

import numpy as np

from ortho_drake.config.scenario import Scenario, Spread, validate

SETTINGS = ("robot", "human", "shared")
# The participant's fields, each drawn from the population spread of the same name.
DRAWN = ("hand.preferred_speed", "hand.grip_stiffness", "hand.reaction_delay",
         "hand.force_limit", "hand.tremor_rms", "gaze.fixation_median",
         "gaze.offtask_glance_rate", "gaze.disengagement")


def _draw(rng: np.random.Generator, spread: Spread) -> float:
    if spread.sd == 0.0:
        return spread.mean
    for _ in range(1000):
        x = rng.normal(spread.mean, spread.sd)
        if spread.lo <= x <= spread.hi:
            return float(x)
    return float(np.clip(spread.mean, spread.lo, spread.hi))


def participant(scenario: Scenario, index: int) -> Scenario:
    """Participant ``index``'s scenario (hand and gaze drawn from the population)."""
    rng = np.random.default_rng([scenario.seed, index])
    p = scenario.population
    s = copy.deepcopy(scenario)
    for field in DRAWN:  # in this order: it is the order of the generator's draws
        section, name = field.split(".")
        setattr(getattr(s, section), name, _draw(rng, getattr(p, name)))
    return validate(s)


def setting_order(scenario: Scenario, index: int) -> list[str]:
    """The randomized order in which participant ``index`` does the three settings."""
    rng = np.random.default_rng([scenario.seed, index, 1])
    return [SETTINGS[i] for i in rng.permutation(len(SETTINGS))]


def trial_scenario(scenario: Scenario, index: int, setting: str) -> Scenario:
    """Participant ``index``'s scenario in ``setting``, with its own seed (tremor, sensor noise,
    gaze): the same trial whatever the order and the number of participants."""
    s = participant(scenario, index)
    s.setting = setting
    s.seed = int(np.random.default_rng([scenario.seed, index, 2 + SETTINGS.index(setting)])
                 .integers(2**31 - 1))
    return validate(s)
