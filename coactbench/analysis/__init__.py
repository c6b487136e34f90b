"""Pure analysis of coactbench runs: arrays in, frozen dataclasses out, no I/O.

Modules: signals (MLS design), sysid (transfer-function estimation, the non-parametric
frequency response; the model's own rules are coactbench.lti, the only project module the
analysis imports), step (step metrics), clearance (Eq. 5-9 model and the sweep fit), backdrive
(free-space force), stiffness (virtual wall, Eq. 11), inertia (Table I), validation (the
residual tests of an identified model and the choice of its structure, decision 0011).

The names below are imported on first use, so `import coactbench.analysis` stays cheap
(scipy is only loaded when an analysis is actually run).
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "mls_sequence": "signals",
    "mls_design": "signals",
    "mls_envelope_db": "signals",
    "held_sequence": "signals",
    "MlsDesign": "signals",
    "estimate_tf": "sysid",
    "simulate_tf": "sysid",
    "frequency_response": "sysid",
    "fit_percent": "sysid",
    "cutoff_hz": "sysid",
    "TfEstimate": "sysid",
    "FrequencyResponse": "sysid",
    "residual_test": "validation",
    "model_residual_test": "validation",
    "compare_structures": "validation",
    "ResidualTest": "validation",
    "StructureSelection": "validation",
    "step_metrics": "step",
    "StepAnalysis": "step",
    "StepMetrics": "step",
    "clearance_model": "clearance",
    "clearance_coefficient": "clearance",
    "clearance_sweep_fit": "clearance",
    "ClearanceModel": "clearance",
    "ClearanceSweepFit": "clearance",
    "backdrive_analysis": "backdrive",
    "BackdriveAnalysis": "backdrive",
    "virtual_wall_analysis": "stiffness",
    "eq11_stiffness_n_per_mm": "stiffness",
    "tip_resolution_mm": "stiffness",
    "VirtualWallAnalysis": "stiffness",
    "inertia_comparison": "inertia",
    "apparent_mass_kg": "inertia",
    "InertiaComparison": "inertia",
}

__all__ = sorted(_EXPORTS)  # noqa: PLE0605 -- a list at run time; the lazy exports are listed once, above


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
