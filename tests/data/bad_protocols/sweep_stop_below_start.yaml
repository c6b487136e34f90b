# bad: the amplitude range runs backwards
kind: clearance_sweep
name: sweep-bad
frequency_hz: 0.2
amplitudes_deg:
  start: 40
  stop: 4
  step: 4
