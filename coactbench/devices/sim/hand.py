"""The virtual operator's interface: a hand that pulls the link along a scripted motion.

The hand is an impedance (the rig's `sim.hand_stiffness_n_per_mm` and damping, at the tip)
between the link and a target the script moves. Each experiment kind writes its own script
(in its module under `kinds/`); the base here is hands off the link. A hand may bring its own
grip (`stiffness_n_per_mm`, `damping_n_s_per_m`, `mass_kg`, at the tip) instead of the rig's:
the World reads them when the hand is set, and the hand's mass moves with the link while
it is attached (the z_width kind's light and firm grips).
"""

from __future__ import annotations

from typing import NamedTuple


class HandTarget(NamedTuple):
    """Where the hand pulls the link (rad) and how fast that point moves (rad/s)."""

    position_rad: float
    velocity_rad_s: float


class Hand:
    """Hands off: the link is taken off, or held clear of the constraint, so the constraint moves
    on its own and never strikes it (the excitation kinds)."""

    link_attached = False
    # the grip at the tip; None: the rig's sim.hand_stiffness_n_per_mm / hand_damping_n_s_per_m, no mass
    stiffness_n_per_mm: float | None = None
    damping_n_s_per_m: float | None = None
    mass_kg: float | None = None

    def target(self, t_s: float, link_rad: float, contact: bool) -> HandTarget | None:
        return None
