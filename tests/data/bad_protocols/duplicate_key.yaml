# bad: name is given twice
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
name: step-other
