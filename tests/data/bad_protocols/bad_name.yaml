# bad: the name is used in file names: [a-z0-9_-]+ only
kind: step
name: Step Response
amplitudes_deg: [0.5, 1]
hold_s: 0.3
