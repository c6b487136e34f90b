# bad: hold_s is required for a step protocol
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
