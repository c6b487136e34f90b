# bad: hold_s is not a number
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: long
