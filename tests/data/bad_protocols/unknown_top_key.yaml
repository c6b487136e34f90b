# bad: a key no kind has
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
colour: red
