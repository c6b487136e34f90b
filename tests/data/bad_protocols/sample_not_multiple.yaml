# bad: every command period must hold a whole number of samples
kind: step
name: step-bad
command_hz: 100
sample_hz: 1050
amplitudes_deg: [0.5, 1]
hold_s: 0.3
