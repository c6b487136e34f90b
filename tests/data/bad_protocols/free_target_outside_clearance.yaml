# bad: the constraint cannot sit 2 deg off a 1.62 deg clearance
kind: free_space
name: free-bad
duration_s: 30
target_clearance_deg: 2.0
