# yaml-language-server: $schema=../schemas/campaign.schema.json
# The paper's five experiments on the built-in rig, three repeats each, judged with guarded
# acceptance (ILAC-G8: a result passes only when mean ± U lies inside its limit).
name: paper-usm
description: Step, MLS identification, free space, clearance sweep and virtual wall, three repeats each.
decision_rule: guarded
seed: 100                      # repeat k of entry i runs with seed 100 + 100*i + k
environment: ""                # e.g. "22 °C, 45 % RH, bench 3"
protocols:
  - protocol: ../protocols/step.yaml
    repeats: 3
    limits:
      delay_s: {max: 0.010}
      steady_state_error_percent: {max: 6}
  - protocol: ../protocols/mls.yaml
    repeats: 3
    limits:
      dc_gain: {min: 0.93, max: 0.99}
      delay_s: {min: 0.005, max: 0.010}
      fit_percent: {min: 70, rule: simple}
  - protocol: ../protocols/free.yaml
    repeats: 3
    limits:
      back_driving_force_max_n: {max: 0.5}
  - protocol: ../protocols/sweep.yaml
    repeats: 3
    limits:
      clearance_slope: {max: 0.060}    # the link must get past 27 deg before it touches
      r_squared: {min: 0.95, rule: simple}
  - protocol: ../protocols/wall.yaml
    repeats: 3
    limits:
      # a bound: its U is mostly the encoder's count, so it is judged on its value
      stiffness_resolution_bound_n_per_mm: {min: 40, rule: simple}
      breakthrough_force_n: {min: 3}
