# bad: a limit with min above max
kind: mls
name: mls-bad
amplitude_deg: 2.2
shift_period_s: 0.02
bits: 4
periods: 20
limits:
  fit_percent: {min: 90, max: 80}
