# bad: the document is a list, not a mapping of keys
- kind: step
- name: step-bad
