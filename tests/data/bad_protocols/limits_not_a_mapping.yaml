# bad: limits maps result names to {min, max, marginal}
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
limits:
  - delay_s
