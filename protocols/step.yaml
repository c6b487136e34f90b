# yaml-language-server: $schema=../schemas/protocol.schema.json
# Paper III.A, Fig. 3: steps of growing amplitude; delay, rise, settling and steady-state error.
kind: step
name: step-response
description: Steps of 0.5, 1, 2, 4 and 8 deg commanded to the USM driver, each held then returned to zero.
command_hz: 100
sample_hz: 1000              # the step plots resolve 1 ms
operator:
  instructions: Take the link off (or hold it well clear of the constraint); the constraint moves on its own.
amplitudes_deg: [0.5, 1, 2, 4, 8]
hold_s: 0.3
return_to_zero: true
limits:
  delay_s: {max: 0.010}
  steady_state_error_percent: {max: 10, marginal: 2}  # judged on every step: it varies with the amplitude (Fig. 3)
