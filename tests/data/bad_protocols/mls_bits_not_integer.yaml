# bad: bits is an integer (N = 2^bits - 1)
kind: mls
name: mls-bad
amplitude_deg: 2.2
shift_period_s: 0.02
bits: 4.5
periods: 20
