"""The workcell's sample clock and time stamps, defined once.

The plant steps every ``SAMPLE_PERIOD_S`` (2 ms: the paper's 500 Hz control loop, section II.B).
Every message of the 500 Hz loop carries the plant step k, and in lockstep its stamp is
k * ``SAMPLE_PERIOD_NS``. The node parameters that name the period (``sample_period_s`` of the
kinematics, controller and replay nodes) exist so that ``ros2 param get`` shows it; they must
agree with this constant, which :func:`pam_pogo_common.params.sample_period` checks at start-up.

Stamps are duck-typed (anything with integer ``sec`` and ``nanosec``, as
``builtin_interfaces/Time``), so this module stays ROS-free.
"""
from __future__ import annotations

from typing import Any

NS_PER_S = 1_000_000_000
SAMPLE_PERIOD_NS = 2_000_000
SAMPLE_PERIOD_S = 0.002
SAMPLE_RATE_HZ = 500
assert round(SAMPLE_PERIOD_S * NS_PER_S) == SAMPLE_PERIOD_NS == NS_PER_S // SAMPLE_RATE_HZ


def stamp_ns(stamp: Any) -> int:
    """A stamp as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def stamp_s(stamp: Any) -> float:
    """A stamp as float seconds (sec + 1e-9 nanosec, as rclpy's clients read /clock)."""
    return stamp.sec + 1e-9 * stamp.nanosec


def ns_as_stamp_s(ns: int) -> float:
    """Integer nanoseconds as :func:`stamp_s` reads the stamp holding them (not ns * 1e-9,
    which differs in the last bits)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return sec + 1e-9 * nanosec


def set_stamp_ns(stamp: Any, ns: int) -> Any:
    """Write integer nanoseconds into a stamp; returns the stamp."""
    stamp.sec, stamp.nanosec = divmod(int(ns), NS_PER_S)
    return stamp


def seconds_to_ns(t: float) -> int:
    """Float seconds to integer nanoseconds, rounded; times before 0 become 0 (a stamp has no
    negative seconds)."""
    return int(round(t * 1e9)) if t > 0.0 else 0


def step_ns(step: int) -> int:
    """The lockstep stamp of plant step ``step`` [ns]."""
    return int(step) * SAMPLE_PERIOD_NS


def step_at_ns(ns: int) -> int:
    """The plant step at or just before ``ns`` (a stamp within 0.5 us before a step's lockstep
    stamp counts as that step)."""
    return (int(ns) + 500) // SAMPLE_PERIOD_NS


def steps_in(seconds: float) -> int:
    """Whole plant steps in a duration, at least one."""
    return max(1, int(round(seconds / SAMPLE_PERIOD_S)))
