"""Protocol templates shipped with the package: copies of the examples in `protocols/`.

`coactbench protocol new KIND` prints one of these; a test keeps them identical to the
examples at the top of the repository.
"""

# kind -> template file in this package
TEMPLATES = {
    "step": "step.yaml",
    "mls": "mls.yaml",
    "free_space": "free.yaml",
    "clearance_sweep": "sweep.yaml",
    "virtual_wall": "wall.yaml",
}
