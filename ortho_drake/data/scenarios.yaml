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
    distraction_onset: time
    distraction_start: 25.0
    distraction_duration: 10.0
  demo:
    w_times: [0.0, 20.0, 40.0]
    w_values: [1.0, 0.0, 1.0]
    thrust: 3.0
    duration: 60.0

# The layered bone without a CT: the paper's synthetic vertebra as a table of layers (foam
# shell 1.5 mm of 0.48 g/cm^3 around 35 mm of 0.24 g/cm^3) and a stylised vertebra in the AR
# scene; the plan in V, and V in W, as the layered model had them. (The default patient is
# the CT phantom.)
synthetic_bone:
  setting: robot
  patient:
    ct: ""
    p_VE: [0.0, 0.0, 0.0]
    d_V: [0.26, -0.17, -0.95]
    p_WV: [0.42, 0.12, 0.05]
    rpy_WV: [0.0, 0.0, 0.35]

# A human lumbar vertebra instead of the synthetic bone: cortical 1.8 g/cm^3 shell (1.2 mm),
# cancellous 0.3 g/cm^3. Thrust at the design feed reaches the human-cortical range.
human_lumbar:
  setting: human
  patient:
    ct: ""
    p_VE: [0.0, 0.0, 0.0]
    d_V: [0.26, -0.17, -0.95]
    p_WV: [0.42, 0.12, 0.05]
    rpy_WV: [0.0, 0.0, 0.35]
    layers:
      - {name: cortical, thickness: 0.0012, density: 1.8}
      - {name: cancellous, thickness: 0.036, density: 0.3}
      - {name: far_cortical, thickness: 0.0012, density: 1.8}

# Full robot control on "hardware" that stays on this machine: the UR5 over LCM (multicast,
# ttl=0) and the Mini40 as a Net F/T box on 127.0.0.1:49152. Run `ortho-drake emulate` with
# this scenario in one terminal and `ortho-drake simulate` with it in another (README, "On
# hardware"). For the real kit change the LCM URL and the box's address and calibration.
emulated_hardware:
  setting: robot
  hardware:
    ur5: !LcmUr5Driver {lcm_url: "udpm://239.255.76.67:7667?ttl=0"}
    ft: !NetFtDriver {address: 127.0.0.1, port: 49152}
