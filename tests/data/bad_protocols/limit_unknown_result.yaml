kind: virtual_wall
name: wall-bad-limit
wall_deg: 10
limits:
  stiffness_resolution_bound_n_per_mm: {min: 40}
  stifness_n_per_mm: {min: 40}
