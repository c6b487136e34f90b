# bad: three problems, each reported on its own line
kind: step
name: step-bad
amplitudes_deg: [0.5, 1]
hold_s: -1
return_to_zero: maybe
speed: 3
