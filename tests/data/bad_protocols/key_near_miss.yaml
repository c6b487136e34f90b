# bad: two mistyped keys, one of a limit's bounds: each names the key it nearly is
kind: step
name: step-typo
amplitudes_deg: [0.5, 1]
hodl_s: 0.3
limits:
  delay_s: {mx: 0.010}
