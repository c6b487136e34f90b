# bad: 48 deg at 5 Hz is 1508 deg/s, above the rig's 720 deg/s
kind: clearance_sweep
name: sweep-bad
amplitudes_deg: [4, 48]
frequency_hz: 5
