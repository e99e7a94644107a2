# Named scenarios for `ortho-drake simulate --scenario_file diagrams/scenarios.yaml
# --scenario_name NAME`. Every field not given keeps its default (the paper's Table I).

# The paper's parameters, full robot control (w = 1).
paper_robot:
  setting: robot

# The paper's parameters, full human control (w = 0).
paper_human:
  setting: human

# The haptic demo: w switches 1 -> 0 -> 1 while the hand pushes through a 3 N stand-in thrust,
# with a 10 s distraction in the w = 0 interval.
haptic_schedule:
  setting: schedule
  protocol:
    distraction_start: 25.0
    distraction_duration: 10.0
  demo:
    w_times: [0.0, 20.0, 40.0]
    w_values: [1.0, 0.0, 1.0]
    thrust: 3.0
    duration: 60.0
