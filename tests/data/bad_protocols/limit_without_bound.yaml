# bad: a limit needs min, max or both
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
limits:
  delay_s:
    marginal: 0.001
