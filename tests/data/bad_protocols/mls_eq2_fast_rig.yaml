# bad: Eq. 2: N*shift_period = 3 * 0.001 s = 3 ms is shorter than the settling time
# (validated against a rig whose driver takes 1000 Hz, so only Eq. 2 fails)
kind: mls
name: mls-bad
command_hz: 1000
sample_hz: 1000
amplitude_deg: 2.2
shift_period_s: 0.001
bits: 2
periods: 20
