# yaml-language-server: $schema=../schemas/protocol.schema.json
# Z-width (Colgate & Brown): which admittance walls (virtual stiffness K, virtual damping B) the rig
# renders stably and passively with a hand pressing on it, measured point by point and set beside the
# sampled-data model's boundary (decision 0013). Each point is its own short run in a sweep folder.
kind: z_width
name: z-width
description: An admittance wall at +2 deg pressed with a light and a firm grip over an 18 x 2 K x B grid (72 points).
command_hz: 100
sample_hz: 1000
settle_s: 0.1
operator:
  instructions: Move the link into the wall, press steadily to about 2 N, hold still, let go when told.
  approach_speed_deg_s: 1
  force_ramp_n_per_s: 10
  press_force_n: 2.0
  hold_s: 1.5
wall_deg: 2
side: positive
stiffness_n_per_mm: [0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.4, 1.7, 2.0, 2.4, 2.8, 3.2, 3.6, 4.0, 4.5]  # K at the tip
damping_n_s_per_m: [0, 3]                            # B, its virtual damping
grips:                                               # the hand at the tip: it moves the limit
  light: {mass_kg: 0.1, stiffness_n_per_mm: 1.0, damping_n_s_per_m: 1.0}
  firm: {mass_kg: 0.3, stiffness_n_per_mm: 3.0, damping_n_s_per_m: 3.0}
rigid: false                                         # true adds the rigid wall (the constraint held still) per grip
criteria:                                            # the verdicts' thresholds
  force_amplitude_n: 0.1        # sustained oscillation: force amplitude in the hold's last half
  growth_ratio: 3.0             # or growing this much over the hold ...
  floor_amplitude_n: 0.03       # ... from above this floor
  min_frequency_hz: 5.0         # slower is the operator's own motion
  energy_tolerance_mj: 0.05     # the passivity observer may dip this far below zero
  excitation_n: 0.3             # the model's force perturbation at the contact's onset (decision 0013)
