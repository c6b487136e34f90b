# bad: a tab indents a nested key
kind: free_space
name: free-bad
duration_s: 30
operator:
	max_freq_hz: 0.2
