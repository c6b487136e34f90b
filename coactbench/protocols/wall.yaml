# yaml-language-server: $schema=../schemas/protocol.schema.json
# Paper V.C, Fig. 8-9: a rigid virtual wall at +10 deg, pushed until the USM gives.
kind: virtual_wall
name: wall-10deg
description: Push the link slowly into a rigid wall at +10 deg, then press harder until the USM slips.
command_hz: 100
sample_hz: 1000
operator:
  instructions: Move the link slowly into the wall, then press harder until it gives.
  approach_speed_deg_s: 2
  force_ramp_n_per_s: 2
  max_force_n: 6
  hold_s: 0.5
wall_deg: 10
side: positive
virtual_stiffness_n_per_mm: null   # rigid: the constraint holds at the wall
limits:
  stiffness_resolution_bound_n_per_mm: {min: 40}
