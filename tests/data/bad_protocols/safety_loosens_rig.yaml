# bad: a protocol may only tighten the rig's safety limits (rig: 30 N)
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
safety:
  max_speed_deg_s: 100
  max_force_n: 50
