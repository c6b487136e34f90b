# bad: the rig allows 720 deg/s = 120 rpm
kind: free_space
name: free-bad
duration_s: 30
operator:
  max_freq_hz: 0.2
  max_speed_rpm: 150
