# bad: a step of 0 deg
kind: step
name: step-bad
amplitudes_deg: [0.5, 0, 2]
hold_s: 0.3
