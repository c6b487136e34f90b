# yaml-language-server: $schema=../schemas/protocol.schema.json
# Paper III.B-C, Fig. 4-5: MLS excitation for identifying the USM + driver transfer function.
kind: mls
name: mls-identification
description: MLS of +/-2.2 deg, shift period 20 ms, N = 15 (the paper's choice), first half for estimation.
command_hz: 100
sample_hz: 1000
operator:
  instructions: Take the link off (or hold it well clear of the constraint); the constraint moves on its own.
amplitude_deg: 2.2           # +/-100 encoder pulses
shift_period_s: 0.02         # 50 Hz shift frequency; 1/(3*0.02) = 16.7 Hz, below the cut-off (Eq. 1 warns)
bits: 4                      # N = 2^4 - 1 = 15
periods: 20
estimation_fraction: 0.5
model: {poles: 2, zeros: 1, delay: true}
limits:
  fit_percent: {min: 80, marginal: 2}
