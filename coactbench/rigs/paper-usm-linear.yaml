# yaml-language-server: $schema=../../schemas/rig.schema.json
# The paper's prototype with a linear USM (exactly its T(s)), ideal encoders and no run-to-run scatter:
# every run of a seed is the nominal physics. For tests of exact arithmetic; `--rig paper-usm-linear`.
rig_id: paper-usm-linear
description: 1-DOF co-actuation module driven by a GTUSM-60 ultrasonic motor, SRI M3701 force sensor at 0.16 m.
geometry:
  link_radius_m: 0.16          # force sensor to the rotation axis
  max_clearance_deg: 1.62      # constraint to link, each side
  link_range_deg: 52.0         # the link moves within +/- this
usm:
  model: GTUSM-60
  rated_torque_n_m: 0.5
  holding_torque_n_m: 0.64     # the wall held until ~4 N at the tip in the paper (4 N x 0.16 m)
  rated_speed_rpm: 120
  encoder_resolution_deg: 0.022
  # identified USM + driver transfer function (Eq. 3), 81.94 % fit
  transfer_function: {num: [179.2, 41386.0], den: [1.0, 240.4, 43170.0], delay_s: 0.007}
  command_hz_max: 100          # the driver takes setpoints over a serial port at 100 Hz
link_encoder:
  resolution_deg: 0.022
force_sensor:
  model: SRI M3701
  range_n: 100.0
  axis: z                      # the paper uses Fz as the normal force
  nonlinearity_percent_fs: 0.5
  accuracy_n: 0.02             # the certificate's accuracy (half-width): 0.02 N + 1 % of the reading
  accuracy_percent_reading: 1.0
  noise_n: 0.02                # sd of the reading at rest (the tare refuses more than 5x this)
inertia:                       # Table I: the earlier DC-motor design, for J1/J2
  link_kg_mm2: 1693.63
  motor_kg_mm2: 3.35
  gear_kg_mm2: 1.20
  gear_ratio: 50.0
safety:
  max_force_n: 30.0
  max_speed_deg_s: 720.0       # the USM's rated 120 rpm
  angle_range_deg: 55.0        # a little beyond the link range: past it the rig is out of its envelope
  max_following_error_deg: 15.0
connection:
  usm: {port: null, baud: 115200, protocol: coact-usm/1, timeout_s: 0.05}
  force_sensor: {port: null, baud: 115200, protocol: sri-m8128, timeout_s: 0.05}
calibration:
  force_tare_n: [0.0, 0.0, 0.0]  # the force zero last recorded (coactbench rig tare)
  date: null
  by: null
  tare_window_s: 0.2           # the zero is measured at rest over this long before (and after) each run
  tare_limit_n: 1.0            # a run refuses a zero further than this from the recorded one
  tare_drift_limit_n: 0.2      # the analysis warns when the zero moved more over a run
instruments:                   # the register: serials, certificates, calibration due dates (YYYY-MM-DD)
  usm_board: {serial: SIM-0001, certificate: null, calibration_due: null}
  link_encoder: {serial: null, certificate: null, calibration_due: null}
  force_sensor: {serial: SIM-0002, certificate: null, calibration_due: null}
sim:
  # what the simulated USM really is; the analysis never reads it (it uses usm.transfer_function)
  plant: {num: [179.2, 41386.0], den: [1.0, 240.4, 43170.0], delay_s: 0.007}
  usm: linear                        # the rotor is exactly the plant's output (no stick-slip, speed limit...)
  usm_encoder: {jitter_counts: 0.0}  # the encoders are ideal quantisers (paper-usm's USM encoder jitters)
  physics_hz: 10000
  coulomb_friction_n: 0.28           # at the tip: the free-space back-driving force is ~0.3-0.4 N
  viscous_damping_n_s_per_m: 0.6     # at the tip
  contact_stiffness_n_per_mm: 2000.0 # at the tip
  contact_damping_n_s_per_m: 20.0
  hand_stiffness_n_per_mm: 2.0       # the virtual operator's grip, at the tip
  hand_damping_n_s_per_m: 8.0
  force_noise_n: 0.01                # white noise, standard deviation, each axis
  seed: 0
  variation: none                   # exactly the nominal physics every run (see paper-usm.yaml)
