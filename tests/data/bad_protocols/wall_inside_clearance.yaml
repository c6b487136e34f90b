# bad: a wall at 1 deg is within the 1.62 deg clearance of home
kind: virtual_wall
name: wall-bad
wall_deg: 1
side: positive
