# yaml-language-server: $schema=../schemas/protocol.schema.json
# Issue 11 (part 3): odd random-phase multisines for the USM's best linear approximation (BLA),
# its noise and its nonlinear distortions (Pintelon & Schoukens), with a T(s) fitted to it.
kind: multisine
name: multisine-bla
description: Odd multisines of 1 s (f0 = 1 Hz) up to 49 Hz at +/-1.1 and +/-2.2 deg peak, 4 realisations of 1 + 2 periods.
command_hz: 100              # the driver's rate: the command is held 10 ms, so lines stay below 50 Hz
sample_hz: 1000
operator:
  instructions: Take the link off (or hold it well clear of the constraint); the constraint moves on its own.
amplitudes_deg: [1.1, 2.2]   # the peak of the command (the largest over the realisations); one level each
period_s: 1.0                # whole command ticks; f0 = 1 Hz; longer than the settling time (Eq. 2)
max_frequency_hz: 49         # the highest odd line, below command_hz/2 and the rig's cut-off (Eq. 1)
group_size: 3                # one odd line in each group of 3 left out: it detects odd distortion
periods: 2                   # steady-state periods per realisation: the noise from their scatter
transient_periods: 1         # discarded before them
realisations: 4              # random phases each: the distortion from their scatter
signal_seed: 1               # the phases and the left-out lines (not the simulator's seed)
limits:
  linear_to_hz: {min: 30}
