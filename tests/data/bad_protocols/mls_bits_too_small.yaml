# bad: N = 2^bits - 1 needs bits >= 2
kind: mls
name: mls-bad
amplitude_deg: 2.2
shift_period_s: 0.02
bits: 1
periods: 20
