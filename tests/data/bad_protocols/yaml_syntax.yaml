# bad: an unclosed flow list
kind: step
name: step-bad
amplitudes_deg: [0.5, 1, 2
hold_s: 0.3
