# bad: operator.max_force is not a key (max_force_n is)
kind: virtual_wall
name: wall-bad
wall_deg: 10
side: positive
operator:
  approach_speed_deg_s: 5
  max_force: 6
