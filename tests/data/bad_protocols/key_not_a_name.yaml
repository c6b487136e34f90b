# bad: YAML 1.1 reads the key `on` as the boolean true
kind: free_space
name: free-bad
duration_s: 30
operator:
  on: true
