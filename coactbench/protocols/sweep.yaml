# yaml-language-server: $schema=../schemas/protocol.schema.json
# Paper V.A, Fig. 6: clearance against amplitude, until the link touches the constraint.
kind: clearance_sweep
name: clearance-sweep
description: Back-and-forth motion at 0.2 Hz with growing amplitude until the link collides with the constraint.
command_hz: 100
sample_hz: 1000
operator:
  instructions: Rotate the link back and forth, a little further each time, until you feel it touch.
amplitudes_deg: {start: 4, stop: 48, step: 4}
frequency_hz: 0.2
cycles_per_amplitude: 1
stop_on_contact: true
limits:
  r_squared: {min: 0.95}
