# bad: the second step leaves the +/-52 deg link range
kind: step
name: step-bad
amplitudes_deg:
  - 0.5
  - 60
hold_s: 0.3
