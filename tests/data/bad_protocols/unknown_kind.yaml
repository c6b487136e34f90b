# bad: there is no kind "sine"
name: sine-bad
kind: sine
