# bad: operator must be a mapping
kind: free_space
name: free-bad
duration_s: 30
operator: fast
