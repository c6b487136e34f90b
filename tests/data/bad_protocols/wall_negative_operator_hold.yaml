# bad: the operator cannot hold for a negative time
kind: virtual_wall
name: wall-bad
wall_deg: 10
operator:
  approach_speed_deg_s: 5
  hold_s: -1
