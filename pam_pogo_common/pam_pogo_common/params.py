"""Declaring parameters with descriptors, and validating them (reject with a reason, never clamp)."""
from __future__ import annotations

from typing import Any, Callable

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node

Validator = Callable[[Any], 'str | None']


def declare(node: Node, name: str, default: Any, description: str, *,
            read_only: bool = False, range_: tuple[float, float] | None = None) -> Any:
    """Declare a parameter with a description (and a float range) and return its value."""
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if range_ is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(range_[0]),
                                                        to_value=float(range_[1]), step=0.0)]
    return node.declare_parameter(name, default, desc).value


def positive(value: Any) -> str | None:
    return None if float(value) > 0 else 'must be positive'


def non_negative(value: Any) -> str | None:
    return None if float(value) >= 0 else 'must be non-negative'


def in_range(lo: float, hi: float) -> Validator:
    def check(value: Any) -> str | None:
        return None if lo <= float(value) <= hi else f'must be in [{lo}, {hi}]'
    return check


def length(n: int) -> Validator:
    def check(value: Any) -> str | None:
        return None if len(value) == n else f'must have {n} elements'
    return check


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


def validate_startup(node: Node, rules: dict[str, Validator]) -> None:
    """Check declared parameter values at start-up; raise ValueError naming the offender."""
    for name, rule in rules.items():
        value = node.get_parameter(name).value
        reason = rule(value)
        if reason:
            raise ValueError(f'{node.get_name()}: parameter {name}={value!r} {reason}')
