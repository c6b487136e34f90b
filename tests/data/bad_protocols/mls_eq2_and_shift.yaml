# bad: Eq. 2 (3 * 4 ms < t_s) and 4 ms is not a whole number of 10 ms command periods
kind: mls
name: mls-bad
amplitude_deg: 2.2
shift_period_s: 0.004
bits: 2
periods: 20
