# bad: only comments, no keys
# kind: step
