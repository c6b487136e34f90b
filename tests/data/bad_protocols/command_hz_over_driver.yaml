# bad: the driver takes setpoints at 100 Hz at most
kind: step
name: step-bad
command_hz: 200
sample_hz: 1000
amplitudes_deg: [0.5, 1]
hold_s: 0.3
