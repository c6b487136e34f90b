# yaml-language-server: $schema=../schemas/protocol.schema.json
# Paper V.B, Fig. 7: the back-driving force while the constraint tracks free random motion.
kind: free_space
name: free-motion
description: Random band-limited motion of the link within Eq. 8 while the constraint follows it.
command_hz: 100
sample_hz: 1000
duration_s: 30
target_clearance_deg: 0.0    # keep the constraint centred on the link
controller:
  compensation: integral     # the paper's law lags 4 % (1 - DC gain) and would touch past ~36 deg
operator:
  instructions: Move the link back and forth slowly and randomly, up to about 50 deg either side of home.
  max_freq_hz: 0.2           # Eq. 8: omega <= 2 pi / 5 rad/s
  amplitude_deg: 52          # the link's whole range (Eq. 8: +/-52 deg)
  max_speed_rpm: 60
limits:
  back_driving_force_max_n: {max: 0.5, marginal: 0.05}
