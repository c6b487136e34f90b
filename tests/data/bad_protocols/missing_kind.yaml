# bad: no kind
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
