# bad: the operator pushes beyond the rig's 30 N safety limit
kind: virtual_wall
name: wall-bad
wall_deg: 10
operator:
  max_force_n: 40
