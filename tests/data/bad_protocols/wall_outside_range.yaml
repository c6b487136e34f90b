# bad: the link only reaches +/-52 deg
kind: virtual_wall
name: wall-bad
side: positive
wall_deg: 60
