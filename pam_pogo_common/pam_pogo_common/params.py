"""Declaring parameters with descriptors, and validating them (reject with a reason, never clamp)."""
from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node

from pam_pogo_core.errors import ConfigError
from pam_pogo_core.timing import SAMPLE_PERIOD_S

Validator = Callable[[Any], 'str | None']


def declare(node: Node, name: str, default: Any, description: str, *,
            read_only: bool = False, range_: tuple[float, float] | None = None) -> Any:
    """Declare a parameter with a description (and a float range) and return its value."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if range_ is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(range_[0]),
                                                        to_value=float(range_[1]), step=0.0)]
    return node.declare_parameter(name, default, desc).value


# -- the validator vocabulary: every node's rules are built from these --------------------
# A rule takes the proposed value and returns None (accepted) or the reason it is refused,
# phrased to follow the parameter's name ("gains_p: must have 9 values ..."). Values are never
# clamped or coerced into range: a refusal changes nothing.
def _real(value: Any) -> float | None:
    """The value as a float, or None: not a number (NaN, bools, text). An infinity is a number:
    a bound decides whether it is in range (``in_range(1.0, open_lo=True)`` takes +inf)."""
    if isinstance(value, bool):
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return None if math.isnan(v) else v


def _interval(lo: float | None, hi: float | None, open_lo: bool, open_hi: bool) -> str:
    if hi is None:
        return f'> {lo}' if open_lo else f'>= {lo}'
    if lo is None:
        return f'< {hi}' if open_hi else f'<= {hi}'
    return f'in {"(" if open_lo else "["}{lo}, {hi}{")" if open_hi else "]"}'


def _inside(v: float, lo: float | None, hi: float | None, open_lo: bool, open_hi: bool) -> bool:
    return ((lo is None or (lo < v if open_lo else lo <= v))
            and (hi is None or (v < hi if open_hi else v <= hi)))


def in_range(lo: float | None = None, hi: float | None = None, *, open_lo: bool = False,
             open_hi: bool = False, note: str = '') -> Validator:
    """A finite number in the interval (closed unless ``open_lo``/``open_hi``; None: unbounded);
    ``note`` (e.g. the unit and why the bound) follows the reason."""
    tail = f' {note}' if note else ''

    def check(value: Any) -> str | None:
        v = _real(value)
        if v is None:
            return 'must be a number'
        if not _inside(v, lo, hi, open_lo, open_hi):
            return f'must be {_interval(lo, hi, open_lo, open_hi)}{tail}'
        return None
    return check


def positive(value: Any) -> str | None:
    v = _real(value)
    return None if v is not None and v > 0 else 'must be positive'


def non_negative(value: Any) -> str | None:
    v = _real(value)
    return None if v is not None and v >= 0 else 'must be non-negative'


def integer(lo: int | None = None, hi: int | None = None) -> Validator:
    """A whole number (an int, or a float with no fraction) in [lo, hi] (None: unbounded)."""
    bound = '' if lo is None and hi is None else ' ' + _interval(lo, hi, False, False)

    def check(value: Any) -> str | None:
        if isinstance(value, int) and not isinstance(value, bool):
            v = value                                   # exact: seeds reach 2**63 - 1
        else:
            f = _real(value)
            v = int(f) if f is not None and math.isfinite(f) and f.is_integer() else None
        if v is None or not _inside(v, lo, hi, False, False):
            return f'must be an integer{bound}'
        return None
    return check


def one_of(*choices: Any, note: str = '') -> Validator:
    tail = f' {note}' if note else ''

    def check(value: Any) -> str | None:
        return None if value in choices else \
            f'must be one of {", ".join(map(str, choices))}{tail}'
    return check


def floats(n: int, *, lo: float | None = None, names: Sequence[str] | None = None) -> Validator:
    """A list of ``n`` finite numbers, each >= ``lo``; ``names`` say what each element is."""
    def check(value: Any) -> str | None:
        try:
            arr = np.asarray(list(value), dtype=float)
        except (TypeError, ValueError):
            return f'must be a list of {n} numbers'
        if arr.shape != (n,):
            what = f' ({", ".join(names)})' if names else ''
            return f'must have {n} values{what}, got {arr.size}'
        if not np.all(np.isfinite(arr)):
            return 'values must be finite'
        if lo is not None and np.any(arr < lo):
            return 'values must be non-negative' if lo == 0 else f'values must be >= {lo}'
        return None
    return check


def length(n: int) -> Validator:
    def check(value: Any) -> str | None:
        return None if len(value) == n else f'must have {n} elements'
    return check


def loadable(load: Callable[[str], Any], *, empty_ok: bool = False) -> Validator:
    """A config file that ``load`` reads without a ConfigError (its message, which names the
    file and the key, is the reason); ``empty_ok``: '' means none and passes."""
    def check(value: Any) -> str | None:
        if empty_ok and not value:
            return None
        try:
            load(str(value))
        except ConfigError as exc:
            return str(exc)
        return None
    return check


def sample_period(value: Any) -> str | None:
    """A node's period parameter: the plant's step, the one constant every node counts in."""
    v = _real(value)
    if v is not None and abs(v - SAMPLE_PERIOD_S) <= 1e-12:
        return None
    return (f'must be the plant\'s sample period {SAMPLE_PERIOD_S} s '
            '(pam_pogo_core.timing.SAMPLE_PERIOD_S)')


def make_validator(rules: dict[str, Validator],
                   apply: Callable[[list], None] | None = None) -> Callable[[list], SetParametersResult]:
    """Build an on-set-parameters callback: every rule must pass or nothing changes.

    ``apply`` is called with the accepted parameters (to update cached values).
    """
    def callback(params: list) -> SetParametersResult:
        for p in params:
            rule = rules.get(p.name)
            if rule is None:
                continue
            try:
                reason = rule(p.value)
            except (TypeError, ValueError) as exc:
                reason = f'invalid value ({exc})'
            if reason:
                return SetParametersResult(successful=False, reason=f'{p.name}: {reason}')
        if apply is not None:
            apply(params)
        return SetParametersResult(successful=True)
    return callback


def check_values(who: str, values: dict[str, Any], rules: dict[str, Validator]) -> None:
    """Check parameter values (name -> value; absent names are not checked) against ``rules``;
    raise ValueError naming the offender, as a node refuses them at start-up. For running a
    node's logic without the node (the in-process runner)."""
    for name, rule in rules.items():
        if name not in values:
            continue
        value = values[name]
        try:
            reason = rule(value)
        except (TypeError, ValueError) as exc:
            reason = f'invalid value ({exc})'
        if reason:
            raise ValueError(f'{who}: parameter {name}={value!r} {reason}')


def validate_startup(node: Node, rules: dict[str, Validator]) -> None:
    """Check declared parameter values at start-up; raise ValueError naming the offender."""
    check_values(node.get_name(), {name: node.get_parameter(name).value for name in rules},
                 rules)
