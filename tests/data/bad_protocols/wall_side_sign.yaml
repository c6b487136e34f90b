# bad: a wall on the positive side at a negative angle
kind: virtual_wall
name: wall-bad
wall_deg: -10
side: positive
