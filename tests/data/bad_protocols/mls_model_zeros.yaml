# bad: the model needs fewer zeros than poles
kind: mls
name: mls-bad
amplitude_deg: 2.2
shift_period_s: 0.02
bits: 4
periods: 20
model:
  poles: 2
  zeros: 2
