"""The smooth blends the workcell's run-time transitions use, defined once.

A cubic smoothstep ``b = 3 x^2 - 2 x^3`` of a fraction x in [0, 1]: it starts and ends with zero
slope, so a quantity blended with it moves with continuous velocity at both ends of the blend.
Users: the controller's engagement fade of the PD force (control.py), the replay's shaping
blend (replay.py), the simulated walker's per-cycle amplitude (walker.py) and the planner's
contact damping ramp (planner/contact.py). The planner's trajectory blends need zero
acceleration at the ends as well and use the quintic of ``planner.normative.smoothstep``.
:func:`hermite_fade` fades out a step in position and velocity with the same continuity (the
replay's new reference installed mid-replay). Scalar and allocation-free: they run in the
500 Hz loop.
"""
from __future__ import annotations


def smoothstep(x: float) -> tuple[float, float]:
    """``(b, db/dx)`` of the cubic smoothstep at ``x`` clamped to [0, 1]: 0 below, 1 above,
    the slope 0 at and beyond both ends."""
    if x <= 0.0:
        return 0.0, 0.0
    if x >= 1.0:
        return 1.0, 0.0
    return x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x)


def hermite_fade(s: float) -> tuple[float, float, float, float]:
    """The cubic Hermite weights that fade a step out over a blend of duration T, ``s`` the
    fraction of it gone (clamped to [0, 1]): an error ``e`` in position and ``ev`` in velocity
    at s = 0 become the offset ``p e + T q ev`` and its velocity ``(dp / T) e + dq ev``, which
    start at exactly ``e`` and ``ev`` and end at zero with zero slope. Returns
    ``(p, dp/ds, q, dq/ds)``: ``p = 1 - smoothstep(s)``, ``q = s (1 - s)^2``."""
    if s >= 1.0:
        return 0.0, 0.0, 0.0, 0.0
    s = max(s, 0.0)
    b, db = smoothstep(s)
    return 1.0 - b, -db, s * (1.0 - s) ** 2, (1.0 - s) * (1.0 - 3.0 * s)
