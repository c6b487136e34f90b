# bad: a second YAML document in the same file
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: 0.3
---
kind: step
