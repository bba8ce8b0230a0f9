"""Safety monitors and the vent latch of the PAM/POGO workcell (ROS-free).

Implements the fault handling of Aoyagi et al. 2007, section II.A.1 (last two paragraphs): all
cylinders are fully vented through the pressure relief valves when a fault condition is detected
-- inconsistent kinematics (six PAM cylinders sense five DOF, a redundant check), abnormally high
velocity, large force-tracking error -- when the watchdog detects a computer malfunction, or when
one of the manual switches held by the operator and by the person stepping in the robot is
pressed. In the same spirit this module also watches the rotation/obliquity hard-stop limits of
section II.A.1 (+-40 deg, +-15 deg, adjustable), chamber and supply pressure range, the
potentiometer range, non-finite data on every stream, and whether the plant really vents.

The state machine: the workcell starts ``VENTED``; :meth:`SafetySupervisor.try_reset` arms it
only when every watched stream is healthy and no fault condition holds; any trip (or a manual
switch) vents it again and latches the first fault until the next accepted reset.

Everything here works on plain numpy arrays and float seconds of one clock (sim time in
lockstep, system time in realtime); the safety node converts messages and publishes. Monitors of
noisy signals are debounced by a time-weighted fault counter (as in automotive diagnostic
debouncing): the counter grows by the elapsed time while the condition held over the last sample
interval and drains at the same rate while it did not; the monitor trips when the counter reaches
its window (and is capped there). A single noisy sample therefore never trips a monitor with a
window of two or more samples, a condition held continuously trips exactly ``window_s`` after
onset, a condition that chatters must hold more than half the time to trip, and a monitor is
clear again at most one window after its condition last held. A window of zero trips on the
first violating sample.

The per-sample methods are allocation-light: preallocated buffers, a handful of vectorized numpy
operations, no string formatting unless a monitor trips.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pam_pogo_core.config import load_yaml
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import (CYLINDER_NAMES, N_CYL, TASK_AXIS_NAMES, TASK_AXIS_UNITS,
                                    Geometry, load_geometry)
from pam_pogo_core.timing import SAMPLE_PERIOD_S

#: Streams the safety node can watch, in the order of the loop (also every node's heartbeat).
STREAMS = ('cylinder_states', 'kinematic_state', 'controller_status', 'gait_phase')
#: The node whose liveness each stream proves.
STREAM_SOURCE = {'cylinder_states': 'plant', 'kinematic_state': 'kinematics',
                 'controller_status': 'controller', 'gait_phase': 'replay'}
#: Manual vent switches (section II.A.1: one for the operator, one for the person in the robot).
MANUAL_SWITCHES = ('operator_vent', 'patient_vent')
#: Fault raised when the plant refuses or fails the re-arm request.
PLANT_RESET_REFUSED = 'plant_reset_refused'
#: Fault raised when a command stream that must have one writer has more.
SECOND_WRITER = 'second_writer'
#: Fault raised when the plant stepped ``missed_cycles_max`` cycles in a row unanswered.
MISSED_CYCLES = 'missed_cycles'

_PAM_AXES = range(0, 5)
_POGO_AXES = range(5, 9)
_MAX_WATCHDOG_TIMEOUT_S = 0.1
_MAX_MISSED_CYCLES = round(_MAX_WATCHDOG_TIMEOUT_S / SAMPLE_PERIOD_S)


class SafetyState(IntEnum):
    """Latched safety state; values match ``pam_pogo_msgs/SafetyStatus.STATE_*``."""

    VENTED = 0
    ARMED = 1


@dataclass(frozen=True)
class Fault:
    """A tripped monitor (or a pressed switch), as reported in the safety status.

    Attributes:
        name: monitor name (the ``fault_name`` of the status).
        value: value that tripped it, in ``unit``.
        threshold: its configured threshold, in ``unit``.
        unit: SI unit of value and threshold ("" for counts and flags).
        onset_s: time the condition started holding (for a watchdog: the last sign of life).
        detected_s: time the monitor tripped (the vent is commanded at this time).
        message: human-readable explanation.
    """

    name: str
    value: float
    threshold: float
    unit: str
    onset_s: float
    detected_s: float
    message: str


# ---------------------------------------------------------------------------------------------
# Monitors
# ---------------------------------------------------------------------------------------------

class Monitor:
    """Base of every monitor: a name, a threshold, a debounce window and the latest evaluation.

    Subclasses set ``holds`` (the latest sample violates), ``value``/``threshold`` (the worst
    element and its limit) and ``label`` (which element), then call :meth:`_debounce`.
    """

    kind = 'monitor'

    def __init__(self, name: str, *, window_s: float, unit: str, description: str,
                 enabled: bool = True) -> None:
        self.name = name
        self.window_s = float(window_s)
        self.unit = unit
        self.description = description
        self.enabled = enabled
        self.holds = False
        self.value = 0.0
        self.threshold = 0.0
        self.label = ''
        self.trips = 0
        self.evaluated = False
        #: largest value / threshold seen while armed since start-up (the margin left, for
        #: tuning; NaN if not a ratio or never armed). Set by the supervisor.
        self.peak_ratio = math.nan
        self.track_peak = False
        #: the same since :meth:`take_recent` last read it (limit monitors: the worst element
        #: and its value), for the operator's warning before a trip.
        self.recent_ratio = math.nan
        self.recent_value = math.nan
        self.recent_label = ''
        self._counter_s = 0.0
        self._last_t: float | None = None
        self._last_holds = False
        self._active = False
        self.onset_s: float | None = None
        self.last_held_s = -math.inf

    @property
    def counter_s(self) -> float:
        """Debounce counter: net time the condition has held [s]."""
        return self._counter_s

    def clear(self) -> None:
        """Forget the condition and the debounce history (on reset, or when not evaluable)."""
        self.holds = False
        self._counter_s = 0.0
        self._last_t = None
        self._last_holds = False
        self._active = False
        self.onset_s = None

    def _debounce(self, t: float) -> bool:
        """Advance the fault counter to time ``t``; True on the sample the monitor trips.

        Returns True once per episode (the first sample at which the condition is sustained);
        the episode ends when the condition clears.
        """
        self.evaluated = True
        last = self._last_t
        if last is not None:
            dt = t - last
            if dt > 0.0:
                # The previous condition is held over the interval (zero-order hold).
                if self._last_holds:
                    # Capped at the window: after the condition clears, the monitor is clear
                    # again within one window however long the fault lasted.
                    self._counter_s = min(self._counter_s + dt, self.window_s)
                else:
                    self._counter_s = max(0.0, self._counter_s - dt)
        self._last_t = t
        self._last_holds = self.holds
        if self.holds:
            self.last_held_s = t
            if self.onset_s is None:
                self.onset_s = t
            # A tiny tolerance so that window_s = k * dt trips at exactly the k-th interval.
            if not self._active and self._counter_s >= self.window_s - 1e-9:
                self._active = True
                return True
            return False
        self._active = False
        if self._counter_s <= 0.0:
            self.onset_s = None
        return False

    def pending(self, now_s: float, clear_s: float) -> bool:
        """The condition holds now, its fault counter has not drained, or it held within the
        last ``clear_s`` (a reset is refused while this is true).

        The hold-off makes an oscillating condition (an over-speed that crosses zero twice a
        cycle) count as persisting between its peaks.
        """
        return self.holds or self._counter_s > 0.0 or now_s - self.last_held_s < clear_s

    @property
    def active(self) -> bool:
        """The monitor has tripped and its condition still holds."""
        return self._active

    def describe(self) -> str:
        """A sentence explaining the latest evaluation (formatted only when needed)."""
        what = f' ({self.label})' if self.label else ''
        rel = '>' if self.holds else '<='
        return (f'{self.name}{what}: {self.value:.6g} {self.unit} {rel} {self.threshold:.6g} '
                f'{self.unit}, held {self._counter_s:.3f} s of a {self.window_s:.3f} s window')

    def take_recent(self) -> tuple[float, float, str]:
        """The largest value / threshold seen while armed since the last call (NaN if none),
        the value and the element; starts the next interval."""
        out = (self.recent_ratio, self.recent_value, self.recent_label)
        self.recent_ratio = self.recent_value = math.nan
        self.recent_label = ''
        return out

    def fault(self, t: float) -> Fault:
        onset = self.onset_s if self.onset_s is not None else t
        return Fault(self.name, float(self.value), float(self.threshold), self.unit, onset, t,
                     self.describe())


class LimitMonitor(Monitor):
    """``|values[i]| > limits[i]`` for some element, sustained over the window.

    Reports the element with the largest ratio to its limit. A non-finite value counts as a
    violation (fail-safe), although the non-finite monitors normally trip first.
    """

    kind = 'limit'

    def __init__(self, name: str, limits: Sequence[float], labels: Sequence[str],
                 units: Sequence[str], *, window_s: float, description: str,
                 enabled: bool = True) -> None:
        self.limits = np.asarray(limits, dtype=float).copy()
        if self.limits.ndim != 1 or len(labels) != self.limits.size or len(units) != self.limits.size:
            raise ValueError(f'{name}: limits, labels and units must have the same length')
        self.labels = tuple(labels)
        self.units = tuple(units)
        super().__init__(name, window_s=window_s, unit=self.units[0], description=description,
                         enabled=enabled)
        self._ratio = np.empty_like(self.limits)

    def update(self, t: float, values: np.ndarray) -> bool:
        ratio = self._ratio
        np.abs(values, out=ratio)
        np.divide(ratio, self.limits, out=ratio)
        i = int(np.argmax(ratio))       # argmax returns the first NaN, which is what we want
        r = float(ratio[i])
        self.holds = not r <= 1.0
        self.value = float(values[i])
        self.threshold = float(self.limits[i])
        self.label = self.labels[i]
        self.unit = self.units[i]
        if self.track_peak:
            if not r <= self.peak_ratio:                    # also replaces the initial NaN
                self.peak_ratio = r
            if not r <= self.recent_ratio:
                self.recent_ratio, self.recent_value, self.recent_label = r, self.value, self.label
        return self._debounce(t)

    def approach(self, warn_ratio: float, interval_s: float) -> str:
        """Why an operator should be warned (the limit was approached since the last call,
        :meth:`take_recent`, to ``warn_ratio`` of it or more, without holding), or ''."""
        r, value, label = self.take_recent()
        if not r >= warn_ratio or self.holds:
            return ''
        i = self.labels.index(label)
        return (f'{self.name}: |{label}| reached {abs(value):.3g} {self.units[i]}, '
                f'{100.0 * r:.0f} % of the {self.limits[i]:.6g} {self.units[i]} limit, in the '
                f'last {interval_s:.2g} s')

    def describe(self) -> str:
        rel = '>' if self.holds else '<='
        return (f'{self.name}: |{self.label}| = {abs(self.value):.6g} {self.unit} {rel} '
                f'{self.threshold:.6g} {self.unit}, held {self.counter_s:.3f} s of a '
                f'{self.window_s:.3f} s window')


class RangeMonitor(Monitor):
    """Some element outside ``[low[i], high[i]]``, sustained over the window."""

    kind = 'range'

    def __init__(self, name: str, low: Sequence[float] | float, high: Sequence[float] | float,
                 labels: Sequence[str], unit: str, *, window_s: float, description: str,
                 enabled: bool = True) -> None:
        n = len(labels)
        self.low = np.broadcast_to(np.asarray(low, dtype=float), (n,)).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=float), (n,)).copy()
        self.labels = tuple(labels)
        super().__init__(name, window_s=window_s, unit=unit, description=description,
                         enabled=enabled)
        self._below = np.empty(n)
        self._above = np.empty(n)

    def update(self, t: float, values: np.ndarray) -> bool:
        below, above = self._below, self._above
        np.subtract(self.low, values, out=below)
        np.subtract(values, self.high, out=above)
        np.maximum(below, above, out=above)
        i = int(np.argmax(above))
        self.holds = not above[i] <= 0.0
        v = float(values[i])
        self.value = v
        self.threshold = float(self.low[i] if v < self.low[i] else self.high[i])
        self.label = self.labels[i]
        return self._debounce(t)

    def describe(self) -> str:
        if self.holds:
            rel = '<' if self.value < self.threshold else '>'
            if not math.isfinite(self.value):
                rel = 'is not within'
        else:
            rel = 'within'
        return (f'{self.name}: {self.label} = {self.value:.6g} {self.unit} {rel} '
                f'{self.threshold:.6g} {self.unit} (range [{self.low.min():.6g}, '
                f'{self.high.max():.6g}] {self.unit}), held {self.counter_s:.3f} s of a '
                f'{self.window_s:.3f} s window')


class FlagMonitor(Monitor):
    """A boolean condition sustained over the window; value is the time it has held [s]."""

    kind = 'flag'

    def __init__(self, name: str, *, window_s: float, description: str,
                 enabled: bool = True, explanation: str = '') -> None:
        super().__init__(name, window_s=window_s, unit='s', description=description,
                         enabled=enabled)
        self.threshold = self.window_s
        self.explanation = explanation or description

    def update(self, t: float, condition: bool) -> bool:
        self.holds = bool(condition)
        tripped = self._debounce(t)
        self.value = self.counter_s
        self.threshold = self.window_s
        return tripped

    def describe(self) -> str:
        state = 'holds' if self.holds else 'clear'
        return (f'{self.name}: {self.explanation} ({state}, held {self.counter_s:.3f} s of a '
                f'{self.window_s:.3f} s window)')


class NonFiniteMonitor(Monitor):
    """Any NaN or infinity in a stream's numeric fields: trips on the first such message."""

    kind = 'nonfinite'

    def __init__(self, name: str, stream: str, *, description: str, enabled: bool = True) -> None:
        super().__init__(name, window_s=0.0, unit='', description=description, enabled=enabled)
        self.stream = stream

    def update(self, t: float, bad_count: int, what: str = '') -> bool:
        self.holds = bad_count > 0
        self.value = float(bad_count)
        self.threshold = 0.0
        if self.holds:
            self.label = what
        return self._debounce(t)

    def describe(self) -> str:
        if not self.holds:
            return f'{self.name}: every value of {self.stream} finite'
        return (f'{self.name}: {int(self.value)} non-finite value(s) in {self.stream}'
                f'{" " + self.label if self.label else ""}')


class WatchdogMonitor(Monitor):
    """A stream (a node's heartbeat) whose newest stamp is older than its timeout.

    ``value`` is the age of the newest message [s]; the onset is the stamp of the last message
    seen, i.e. the node's last sign of life.
    """

    kind = 'watchdog'

    def __init__(self, name: str, stream: str, timeout_s: float, *, description: str) -> None:
        super().__init__(name, window_s=0.0, unit='s', description=description)
        self.stream = stream
        self.threshold = float(timeout_s)

    def set_age(self, t: float, age_s: float, last_stamp_s: float) -> bool:
        self.value = age_s
        r = age_s / self.threshold
        if self.track_peak and not r <= self.peak_ratio:
            self.peak_ratio = r
        # Stale once the age reaches the timeout (a tolerance absorbs float sums of 2 ms steps).
        self.holds = age_s >= self.threshold - 1e-9
        tripped = self._debounce(t)
        if self.holds:
            self.onset_s = last_stamp_s
        return tripped

    def describe(self) -> str:
        node = STREAM_SOURCE.get(self.stream, '?')
        if self.holds:
            return (f'{self.name}: no {self.stream} ({node} heartbeat) for {self.value:.4f} s >= '
                    f'timeout {self.threshold:.4f} s')
        return f'{self.name}: {self.stream} age {self.value:.4f} s < {self.threshold:.4f} s'


class EventMonitor(Monitor):
    """Something that happens rather than a level: a manual switch, a refused plant reset,
    a clock that jumps back. Holds nothing afterwards; the latch keeps the vent."""

    kind = 'event'

    def __init__(self, name: str, *, description: str) -> None:
        super().__init__(name, window_s=0.0, unit='', description=description)
        self.threshold = 0.0
        self.message = ''

    def fire(self, t: float, value: float, message: str) -> None:
        self.value = float(value)
        self.message = message
        self.onset_s = t
        self.evaluated = True

    def describe(self) -> str:
        return self.message or f'{self.name}: not triggered'


class MissedCycleMonitor(Monitor):
    """Plant cycles in a row stepped without their valve command (missed deadlines).

    The plant counts them (``CylinderStates.missed_cycles``: in realtime the command answering
    sample k is due before the plant steps k + 1; in lockstep the plant waits, so the count
    stays 0 unless the controller is silent for the plant's ``lockstep_timeout_s``). ``value`` is the run reported with the newest sample; it trips once the run reaches
    ``threshold`` cycles. The onset is the stamp of the first sample of the run the monitor saw.
    """

    kind = 'cycles'

    def __init__(self, name: str, limit_cycles: int, *, description: str) -> None:
        super().__init__(name, window_s=0.0, unit='cycles', description=description)
        self.threshold = float(limit_cycles)
        self._run_start_s: float | None = None

    def update(self, t: float, run: int) -> bool:
        self.value = float(run)
        if run <= 0:
            self._run_start_s = None
        elif self._run_start_s is None:
            self._run_start_s = t
        r = self.value / self.threshold
        if self.track_peak and not r <= self.peak_ratio:
            self.peak_ratio = r
        self.holds = self.value >= self.threshold
        tripped = self._debounce(t)
        if self.holds:
            self.onset_s = self._run_start_s
        return tripped

    def describe(self) -> str:
        rel = '>=' if self.holds else '<'
        return (f'{self.name}: the plant stepped {int(self.value)} cycles in a row without the '
                f"controller's valve command {rel} limit {int(self.threshold)}")


class WriterMonitor(Monitor):
    """A command stream that must have one writer has more (graph introspection by the node):
    trips on the first check that sees it; ``value`` is the largest writer count."""

    kind = 'writers'

    def __init__(self, name: str, *, description: str) -> None:
        super().__init__(name, window_s=0.0, unit='writers', description=description)
        self.threshold = 1.0
        self.problems: tuple[str, ...] = ()

    def update(self, t: float, problems: Sequence[str], most_writers: int) -> bool:
        self.problems = tuple(problems)
        self.holds = bool(self.problems)
        self.value = float(most_writers)
        return self._debounce(t)

    def describe(self) -> str:
        if not self.holds:
            return f'{self.name}: every command stream has at most one writer'
        return f'{self.name}: ' + '; '.join(self.problems)


# ---------------------------------------------------------------------------------------------
# The plant's side of the vent commands
# ---------------------------------------------------------------------------------------------

class VentCount:
    """The plant's side of the safety node's numbered vent commands (docs/SAFETY.md "Time").

    The safety node counts the vent commands it sends (``Heartbeat.vents``) and numbers each
    (``VentCommand.number``); a plant may learn of a command first from either topic (DDS orders
    samples per topic only). Each command vents the plant once: a heartbeat still bringing the
    count of a command applied from its message, or the message of a command a heartbeat
    applied, arriving after a reset that came in between, is no new vent. A restarted safety
    node numbers anew: its heartbeats are stamped after the count held here. When in doubt,
    vent. Stamps [ns] are the senders' (a heartbeat's is its sample's).
    """

    # A command counted by a heartbeat is stamped at or before that heartbeat's sample, up to a
    # few ms later (a switch pressed at the same sim time is stamped 1 ns on; a realtime
    # watchdog at the wall time, after the newest sample's slot).
    SAME_COMMAND_NS = 10_000_000

    def __init__(self) -> None:
        self.count = -1              # the count seen (from a heartbeat or a command); -1: none
        self._count_ns = 0           # stamp of what set it
        self._applied = (0, 0, 0)    # numbers in (lo, hi] applied from a heartbeat stamped ns

    def on_heartbeat(self, vents: int, stamp_ns: int) -> bool:
        """A heartbeat's count; true if it vents (a command not seen yet)."""
        if vents > self.count >= 0 or (self.count < 0 < vents):
            self._applied = (max(self.count, 0), vents, stamp_ns)
            self.count, self._count_ns = vents, stamp_ns
            return True
        if vents < self.count and stamp_ns > self._count_ns:
            # Sent after the count held here: a restarted safety node (one sent before is a
            # heartbeat still on its way when a command's message raised the count).
            self._applied = (0, 0, 0)
            self.count, self._count_ns = vents, stamp_ns
        elif self.count < 0:
            self.count, self._count_ns = vents, stamp_ns
        return False

    def on_command(self, number: int, stamp_ns: int) -> bool:
        """A vent command (``vent: true``) numbered ``number`` (0: unnumbered); false if a
        heartbeat applied it already."""
        lo, hi, applied_ns = self._applied
        if lo < number <= hi and stamp_ns <= applied_ns + self.SAME_COMMAND_NS:
            return False
        if number > self.count:
            self.count, self._count_ns = number, stamp_ns
        return True


# ---------------------------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds, windows and watched streams (the ``safety`` node parameters).

    Every threshold is in SI units; every ``*_window_s`` is the debounce window of its monitor.
    Build it with :meth:`from_mapping` (validates and names the offender) or directly and call
    :meth:`validate`.
    """

    watched_streams: tuple[str, ...] = STREAMS
    watchdog_timeout_s: tuple[float, ...] = (0.02, 0.02, 0.02, 0.02)
    arm_wall_timeout_s: float = 1.0
    redundancy_residual_max_m: float = 0.0005
    redundancy_window_s: float = 0.01
    kinematics_invalid_window_s: float = 0.004
    pelvis_velocity_limit: tuple[float, ...] = (0.6, 0.6, 0.6, 2.5, 2.0)
    pogo_velocity_limit: tuple[float, ...] = (8.0, 0.8, 8.0, 0.8)
    overspeed_window_s: float = 0.01
    force_error_max_n: tuple[float, ...] = (25.0,) * 6 + (15.0,) * 4
    force_error_window_s: float = 1.0
    rotation_limit_rad: float = 0.6981
    obliquity_limit_rad: float = 0.2618
    hard_stop_window_s: float = 0.004
    chamber_pressure_min_pa: float = 20000.0
    chamber_pressure_max_pa: float = 600000.0
    supply_pressure_min_pa: float = 300000.0
    supply_pressure_max_pa: float = 450000.0
    pressure_window_s: float = 0.01
    cylinder_length_min_m: tuple[float, ...] = (0.445,) * 6 + (0.265,) * 4
    cylinder_length_max_m: tuple[float, ...] = (0.755,) * 6 + (0.535,) * 4
    cylinder_length_window_s: float = 0.004
    plant_vent_grace_s: float = 0.1
    reset_clear_s: float = 0.2
    missed_cycles_max: float = 10.0

    # -- construction --
    @classmethod
    def from_mapping(cls, params: Mapping[str, Any], geom: Geometry | None = None,
                     *, length_margin_m: float | None = None) -> 'SafetyConfig':
        """Build from a parameter mapping (node parameters or YAML); unknown keys are an error.

        Args:
            params: parameter names of this dataclass; ``cylinder_length_margin_m`` is accepted
                instead of explicit length bounds when ``geom`` is given.
            geom: device geometry: the cylinder length bounds become its stroke widened by the
                margin, and the hard-stop and pressure thresholds are checked against it.
            length_margin_m: overrides ``params['cylinder_length_margin_m']``.

        Raises:
            ConfigError: unknown, missing or invalid values, naming the parameter.
        """
        known = {f for f in cls.__dataclass_fields__}
        data = dict(params)
        margin = data.pop('cylinder_length_margin_m', None)
        if length_margin_m is not None:
            margin = length_margin_m
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f'safety: unknown parameter(s) {unknown}')
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            default = cls.__dataclass_fields__[key].default
            if isinstance(default, tuple):
                if isinstance(value, (str, bytes)) or not hasattr(value, '__len__'):
                    raise ConfigError(f'safety: {key} must be a list, got {value!r}')
                kwargs[key] = tuple(value) if key == 'watched_streams' else tuple(
                    _as_float(key, v) for v in value)
            else:
                kwargs[key] = _as_float(key, value)
        if geom is not None:
            if margin is None:
                margin = 0.005
            margin = _as_float('cylinder_length_margin_m', margin)
            if margin < 0.0:
                raise ConfigError('safety: cylinder_length_margin_m must be non-negative')
            kwargs.setdefault('cylinder_length_min_m',
                              tuple(float(x) for x in geom.min_length_m - margin))
            kwargs.setdefault('cylinder_length_max_m',
                              tuple(float(x) for x in geom.max_length_m + margin))
        cfg = cls(**kwargs)
        cfg.validate(geom)
        return cfg

    def validate(self, geom: Geometry | None = None) -> None:
        """Check every value; raise ConfigError naming the first bad one and why.

        Raises:
            ConfigError: the reason, e.g. a hard-stop limit beyond the mechanical stop (the
                monitor could never trip) or a pressure range that excludes atmosphere.
        """
        s = self.watched_streams
        bad = [x for x in s if x not in STREAMS]
        if bad:
            raise ConfigError(f'safety: watched_streams has unknown stream(s) {bad}; '
                              f'choose from {list(STREAMS)}')
        if len(set(s)) != len(s):
            raise ConfigError(f'safety: watched_streams lists a stream twice: {list(s)}')
        if 'cylinder_states' not in s:
            raise ConfigError('safety: watched_streams must include cylinder_states: it is the '
                              "plant's heartbeat and the clock of the in-loop monitors")
        if len(self.watchdog_timeout_s) != len(s):
            raise ConfigError(f'safety: watchdog_timeout_s needs one timeout per watched stream '
                              f'({len(s)}), got {len(self.watchdog_timeout_s)}')
        for name, t in zip(s, self.watchdog_timeout_s):
            if not 0.0 < t <= _MAX_WATCHDOG_TIMEOUT_S:
                raise ConfigError(f'safety: watchdog_timeout_s for {name} = {t} s must be in '
                                  f'(0, {_MAX_WATCHDOG_TIMEOUT_S}] s')
        _positive('arm_wall_timeout_s', self.arm_wall_timeout_s)
        _positive('redundancy_residual_max_m', self.redundancy_residual_max_m)
        _positive('rotation_limit_rad', self.rotation_limit_rad)
        _positive('obliquity_limit_rad', self.obliquity_limit_rad)
        _positive('plant_vent_grace_s', self.plant_vent_grace_s)
        n = self.missed_cycles_max
        if not (n == int(n) and 1 <= n <= _MAX_MISSED_CYCLES):
            raise ConfigError(f'safety: missed_cycles_max = {n} must be a whole number of cycles '
                              f'in [1, {_MAX_MISSED_CYCLES}]')
        for key in ('redundancy_window_s', 'kinematics_invalid_window_s', 'overspeed_window_s',
                    'force_error_window_s', 'hard_stop_window_s', 'pressure_window_s',
                    'cylinder_length_window_s', 'reset_clear_s'):
            v = getattr(self, key)
            if not (math.isfinite(v) and 0.0 <= v <= 10.0):
                raise ConfigError(f'safety: {key} = {v} s must be in [0, 10] s')
        for key, n in (('pelvis_velocity_limit', 5), ('pogo_velocity_limit', 4),
                       ('force_error_max_n', N_CYL), ('cylinder_length_min_m', N_CYL),
                       ('cylinder_length_max_m', N_CYL)):
            v = getattr(self, key)
            if len(v) != n:
                raise ConfigError(f'safety: {key} needs {n} values, got {len(v)}')
            if key.endswith('limit') or key == 'force_error_max_n':
                for i, x in enumerate(v):
                    if not (math.isfinite(x) and x > 0.0):
                        raise ConfigError(f'safety: {key}[{i}] = {x} must be positive')
        lo = np.asarray(self.cylinder_length_min_m)
        hi = np.asarray(self.cylinder_length_max_m)
        if not np.all(np.isfinite(lo) & np.isfinite(hi) & (lo < hi)):
            raise ConfigError('safety: cylinder length bounds must be finite with min < max')
        if not 0.0 <= self.chamber_pressure_min_pa < self.chamber_pressure_max_pa:
            raise ConfigError('safety: need 0 <= chamber_pressure_min_pa < chamber_pressure_max_pa')
        if not 0.0 <= self.supply_pressure_min_pa < self.supply_pressure_max_pa:
            raise ConfigError('safety: need 0 <= supply_pressure_min_pa < supply_pressure_max_pa')
        if geom is None:
            return
        if self.rotation_limit_rad > geom.rotation_limit_rad + 1e-9:
            raise ConfigError(f'safety: rotation_limit_rad {self.rotation_limit_rad} exceeds the '
                              f'mechanical hard stop {geom.rotation_limit_rad} rad of the geometry: '
                              'the monitor could never trip')
        if self.obliquity_limit_rad > geom.obliquity_limit_rad + 1e-9:
            raise ConfigError(f'safety: obliquity_limit_rad {self.obliquity_limit_rad} exceeds '
                              f'the mechanical hard stop {geom.obliquity_limit_rad} rad of the '
                              'geometry: the monitor could never trip')
        atm, supply = geom.atmosphere_pa, geom.supply_pressure_pa
        if self.chamber_pressure_min_pa >= atm:
            raise ConfigError(f'safety: chamber_pressure_min_pa {self.chamber_pressure_min_pa} Pa '
                              f'must be below atmosphere ({atm} Pa) or vented chambers would trip')
        if self.chamber_pressure_max_pa <= supply:
            raise ConfigError(f'safety: chamber_pressure_max_pa {self.chamber_pressure_max_pa} Pa '
                              f'must exceed the supply ({supply} Pa absolute)')
        if not self.supply_pressure_min_pa < supply < self.supply_pressure_max_pa:
            raise ConfigError(f'safety: the supply pressure of the geometry ({supply} Pa absolute) '
                              f'is outside [supply_pressure_min_pa, supply_pressure_max_pa] = '
                              f'[{self.supply_pressure_min_pa}, {self.supply_pressure_max_pa}] Pa')

    def timeout(self, stream: str) -> float:
        return self.watchdog_timeout_s[self.watched_streams.index(stream)]

    def reaction_time_s(self, monitor: str, cycle_s: float = SAMPLE_PERIOD_S) -> float:
        """Worst-case time from fault onset to the vent command for a monitor [s].

        The debounce window plus one sample period to see it, or the watchdog timeout (a stream
        is stale once its newest stamp is that old; checked on every sample and every /clock
        tick in lockstep). The vent is commanded in the same callback that trips it.
        """
        if monitor.startswith('watchdog_'):
            return self.timeout(monitor[len('watchdog_'):])
        if monitor == MISSED_CYCLES:
            return self.missed_cycles_max * cycle_s
        windows = {
            'kinematics_redundancy': self.redundancy_window_s,
            'kinematics_invalid': self.kinematics_invalid_window_s,
            'pelvis_overspeed': self.overspeed_window_s,
            'pogo_overspeed': self.overspeed_window_s,
            'force_tracking': self.force_error_window_s,
            'rotation_limit': self.hard_stop_window_s,
            'obliquity_limit': self.hard_stop_window_s,
            'chamber_pressure': self.pressure_window_s,
            'supply_pressure': self.pressure_window_s,
            'cylinder_length': self.cylinder_length_window_s,
            'plant_vented': self.plant_vent_grace_s,
        }
        return windows.get(monitor, 0.0) + cycle_s


def _as_float(key: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ConfigError(f'safety: {key} must be a number, got {value!r}')
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'safety: {key} must be a number, got {value!r}') from exc
    if not math.isfinite(v):
        raise ConfigError(f'safety: {key} must be finite, got {value!r}')
    return v


def _positive(key: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f'safety: {key} = {value} must be positive')


# ---------------------------------------------------------------------------------------------
# Supervisor: monitors + latch
# ---------------------------------------------------------------------------------------------

@dataclass
class _Stream:
    name: str
    timeout_s: float
    watchdog: WatchdogMonitor
    nonfinite: NonFiniteMonitor
    last_stamp_s: float = -math.inf
    last_wall_s: float = -math.inf
    received: int = 0


class SafetySupervisor:
    """Every monitor of the safety node and the vent latch, fed with arrays.

    The ``on_*`` methods take one message's data each and return True when this very call
    vented the workcell (ARMED -> VENTED): the caller must command the vent at once, in the same
    callback (detection-to-vent within one control cycle). Trips while already vented latch the
    first fault (if none is latched) but need no new vent command.

    Args:
        config: thresholds and windows.
    """

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self.state = SafetyState.VENTED
        self.latched: Fault | None = None
        #: incremented on every change of state or latched fault (publish the status then)
        self.version = 0
        self.now_s = -math.inf
        self.vent_reason = 'start-up'
        self._plant_reset_pending = False
        self._build(config)

    # -- set-up --
    def _build(self, cfg: SafetyConfig) -> None:
        watched = set(cfg.watched_streams)
        self.streams: dict[str, _Stream] = {}
        for name in STREAMS:
            if name not in watched:
                continue
            node = STREAM_SOURCE[name]
            wd = WatchdogMonitor(f'watchdog_{name}', name, cfg.timeout(name),
                                 description=f'{node} heartbeat: newest {name} older than the '
                                             'timeout')
            nf = NonFiniteMonitor(f'nonfinite_{name}', name,
                                  description=f'NaN or infinity in {name}')
            self.streams[name] = _Stream(name, cfg.timeout(name), wd, nf)
        kin = 'kinematic_state' in watched
        ctl = 'controller_status' in watched
        pam_labels = TASK_AXIS_NAMES[:5]
        pogo_labels = TASK_AXIS_NAMES[5:]
        self.redundancy = LimitMonitor(
            'kinematics_redundancy', [cfg.redundancy_residual_max_m], ['residual'], ['m'],
            window_s=cfg.redundancy_window_s, enabled=kin,
            description='inconsistent kinematics: RMS misfit of the six PAM cylinder lengths to '
                        'the best 5-DOF pose')
        self.kin_invalid = FlagMonitor(
            'kinematics_invalid', window_s=cfg.kinematics_invalid_window_s, enabled=kin,
            description='kinematics solver did not converge on the cylinder lengths',
            explanation='kinematics reports valid=false (the lengths fit no pose)')
        self.pelvis_speed = LimitMonitor(
            'pelvis_overspeed', cfg.pelvis_velocity_limit, pam_labels,
            [u + '/s' for u in TASK_AXIS_UNITS[:5]],
            window_s=cfg.overspeed_window_s, enabled=kin,
            description='abnormally high pelvis velocity (x, y, z, rotation, obliquity)')
        self.pogo_speed = LimitMonitor(
            'pogo_overspeed', cfg.pogo_velocity_limit, pogo_labels,
            [u + '/s' for u in TASK_AXIS_UNITS[5:]],
            window_s=cfg.overspeed_window_s, enabled=kin,
            description='abnormally high POGO velocity (hip angles, knee cylinder lengths)')
        self.rotation = LimitMonitor(
            'rotation_limit', [cfg.rotation_limit_rad], ['rotation'], ['rad'],
            window_s=cfg.hard_stop_window_s, enabled=kin,
            description='pelvic rotation beyond the hard-stop limit')
        self.obliquity = LimitMonitor(
            'obliquity_limit', [cfg.obliquity_limit_rad], ['obliquity'], ['rad'],
            window_s=cfg.hard_stop_window_s, enabled=kin,
            description='pelvic obliquity beyond the hard-stop limit')
        self.force = LimitMonitor(
            'force_tracking', cfg.force_error_max_n, CYLINDER_NAMES, ['N'] * N_CYL,
            window_s=cfg.force_error_window_s, enabled=ctl,
            description='large force-tracking error |desired - measured| of a cylinder')
        chambers = tuple(f'{c}.a' for c in CYLINDER_NAMES) + tuple(f'{c}.b' for c in CYLINDER_NAMES)
        self.chamber = RangeMonitor(
            'chamber_pressure', cfg.chamber_pressure_min_pa, cfg.chamber_pressure_max_pa,
            chambers, 'Pa', window_s=cfg.pressure_window_s,
            description='chamber pressure (absolute) out of range')
        self.supply = RangeMonitor(
            'supply_pressure', cfg.supply_pressure_min_pa, cfg.supply_pressure_max_pa,
            ['supply'], 'Pa', window_s=cfg.pressure_window_s,
            description='supply pressure (absolute) out of range')
        self.length = RangeMonitor(
            'cylinder_length', cfg.cylinder_length_min_m, cfg.cylinder_length_max_m,
            CYLINDER_NAMES, 'm', window_s=cfg.cylinder_length_window_s,
            description='potentiometer length outside the cylinder stroke (sensor fault)')
        self.plant_vented = FlagMonitor(
            'plant_vented', window_s=cfg.plant_vent_grace_s,
            description='the plant reports vented while the safety node is armed',
            explanation='the plant vented on its own while armed (its dead-man, its own fault, '
                        'or it did not accept /plant/reset_vent)')
        self.plant_ignores_vent = FlagMonitor(
            'plant_ignores_vent', window_s=cfg.plant_vent_grace_s,
            description='the plant reports not vented although the vent is commanded',
            explanation='the plant does not vent although the vent is commanded (the vent '
                        'command is re-sent)')
        self.switches = {s: EventMonitor(s, description=f'manual {s.replace("_", " ")} switch')
                         for s in MANUAL_SWITCHES}
        self.plant_reset = EventMonitor(PLANT_RESET_REFUSED,
                                        description='the plant refused or failed the re-arm')
        self.time_jump = EventMonitor('time_jump',
                                      description='cylinder_states stamps went backwards')
        self.missed_cycles = MissedCycleMonitor(
            MISSED_CYCLES, int(cfg.missed_cycles_max),
            description="the plant stepped cycles in a row without the controller's valve "
                        'command (realtime deadlines; the plant counts them)')
        self.writers = WriterMonitor(SECOND_WRITER, description='a command stream (valve '
                                     'commands, vent, reference, safety heartbeat) that must '
                                     'have one writer has more')
        self._pressure_buf = np.empty(2 * N_CYL)
        self._supply_buf = np.empty(1)
        self._scalar_buf = np.empty(1)

    @property
    def monitors(self) -> list[Monitor]:
        """Every monitor, in the order of the fault table (for diagnostics)."""
        out: list[Monitor] = []
        for s in self.streams.values():
            out += [s.watchdog, s.nonfinite]
        out += [self.redundancy, self.kin_invalid, self.pelvis_speed, self.pogo_speed,
                self.rotation, self.obliquity, self.force, self.chamber, self.supply, self.length,
                self.plant_vented, self.plant_ignores_vent, *self.switches.values(),
                self.plant_reset, self.time_jump, self.missed_cycles, self.writers]
        return out

    def monitor(self, name: str) -> Monitor:
        for m in self.monitors:
            if m.name == name:
                return m
        raise KeyError(f'no safety monitor named {name!r}')

    def reconfigure(self, config: SafetyConfig) -> None:
        """Apply new thresholds and windows, keeping the state, the latch and stream history.

        Raises:
            ConfigError: the watched streams differ (subscriptions are fixed at start-up).
        """
        if config.watched_streams != self.config.watched_streams:
            raise ConfigError('safety: watched_streams cannot change at run time')
        old_streams = self.streams
        old_writers = self.writers
        self.config = config
        self._build(config)
        self.writers = old_writers          # no thresholds: keep what the node last saw
        for name, s in self.streams.items():
            o = old_streams[name]
            s.last_stamp_s, s.last_wall_s, s.received = o.last_stamp_s, o.last_wall_s, o.received
        self._set_peak_tracking(self.state is SafetyState.ARMED)

    # -- the trip / latch --
    def _set_peak_tracking(self, on: bool) -> None:
        for m in self.monitors:
            m.track_peak = on

    def _trip(self, mon: Monitor, t: float) -> bool:
        mon.trips += 1
        if self.state is SafetyState.ARMED:
            self.state = SafetyState.VENTED
            self._set_peak_tracking(False)
            self.latched = mon.fault(t)
            self.vent_reason = mon.name
            self.version += 1
            return True
        if self.latched is None:
            self.latched = mon.fault(t)
            self.version += 1
        return False

    def _advance(self, t: float) -> None:
        if t > self.now_s:
            self.now_s = t

    def _seen(self, stream: _Stream, stamp_s: float, wall_s: float | None) -> None:
        if stamp_s > stream.last_stamp_s:
            stream.last_stamp_s = stamp_s
        stream.last_wall_s = wall_s if wall_s is not None else stream.last_wall_s
        stream.received += 1

    # -- per-message monitors (the hot path) --
    def on_cylinder_states(self, stamp_s: float, length_m: np.ndarray, pressure_a_pa: np.ndarray,
                           pressure_b_pa: np.ndarray, supply_pressure_pa: float, vented: bool,
                           wall_s: float | None = None, missed_cycles: int = 0) -> bool:
        """Check one potentiometer/pressure sample; also runs the watchdog of the other streams.

        Args:
            stamp_s: sample time [s].
            length_m, pressure_a_pa, pressure_b_pa: (10,) arrays [m, Pa absolute].
            supply_pressure_pa: [Pa absolute].
            vented: the plant's relief valves are open.
            wall_s: arrival time on a monotonic wall clock [s] (arming needs fresh streams).
            missed_cycles: the plant's run of cycles stepped without their valve command.

        Returns:
            True when this sample vented the workcell (command the vent now).
        """
        s = self.streams['cylinder_states']
        vent = False
        if stamp_s < s.last_stamp_s:
            vent |= self._time_went_back(stamp_s, s.last_stamp_s - stamp_s)
        self._advance(stamp_s)
        self._seen(s, stamp_s, wall_s)
        pbuf = self._pressure_buf
        pbuf[:N_CYL] = pressure_a_pa
        pbuf[N_CYL:] = pressure_b_pa
        lengths = np.asarray(length_m, dtype=float)
        bad = (N_CYL - int(np.count_nonzero(np.isfinite(lengths)))
               + 2 * N_CYL - int(np.count_nonzero(np.isfinite(pbuf)))
               + (0 if math.isfinite(supply_pressure_pa) else 1))
        if s.nonfinite.update(stamp_s, bad, 'lengths/pressures'):
            vent |= self._trip(s.nonfinite, stamp_s)
        else:
            if self.length.update(stamp_s, lengths):
                vent |= self._trip(self.length, stamp_s)
            if self.chamber.update(stamp_s, pbuf):
                vent |= self._trip(self.chamber, stamp_s)
            self._supply_buf[0] = supply_pressure_pa
            if self.supply.update(stamp_s, self._supply_buf):
                vent |= self._trip(self.supply, stamp_s)
        armed = self.state is SafetyState.ARMED
        if self.plant_vented.update(stamp_s, armed and vented and not self._plant_reset_pending):
            vent |= self._trip(self.plant_vented, stamp_s)
        if self.plant_ignores_vent.update(stamp_s, (not armed) and not vented):
            self._trip(self.plant_ignores_vent, stamp_s)
        if self.missed_cycles.update(stamp_s, missed_cycles):
            vent |= self._trip(self.missed_cycles, stamp_s)
        vent |= self._check_others(stamp_s)
        return vent

    def on_kinematic_state(self, stamp_s: float, position: np.ndarray, velocity: np.ndarray,
                           redundancy_residual_m: float, valid: bool,
                           wall_s: float | None = None) -> bool:
        """Check one kinematic state: redundancy, solver validity, over-speed, hard stops.

        Args:
            stamp_s: stamp of the CylinderStates it was solved from [s].
            position, velocity: (9,) task position and velocity [m, rad; m/s, rad/s].
            redundancy_residual_m: RMS misfit of the six PAM lengths [m].
            valid: the solver converged (else position holds the last good value).

        Returns:
            True when this message vented the workcell.
        """
        s = self.streams['kinematic_state']
        self._seen(s, stamp_s, wall_s)
        self._advance(stamp_s)
        pos = np.asarray(position, dtype=float)
        vel = np.asarray(velocity, dtype=float)
        bad = (18 - int(np.count_nonzero(np.isfinite(pos)))
               - int(np.count_nonzero(np.isfinite(vel)))
               + (1 if valid and not math.isfinite(redundancy_residual_m) else 0))
        vent = False
        if s.nonfinite.update(stamp_s, bad, 'position/velocity/residual'):
            return self._trip(s.nonfinite, stamp_s)
        if self.kin_invalid.update(stamp_s, not valid):
            vent |= self._trip(self.kin_invalid, stamp_s)
        if valid:
            self._scalar_buf[0] = redundancy_residual_m
            if self.redundancy.update(stamp_s, self._scalar_buf):
                vent |= self._trip(self.redundancy, stamp_s)
        if self.pelvis_speed.update(stamp_s, vel[:5]):
            vent |= self._trip(self.pelvis_speed, stamp_s)
        if self.pogo_speed.update(stamp_s, vel[5:]):
            vent |= self._trip(self.pogo_speed, stamp_s)
        if self.rotation.update(stamp_s, pos[3:4]):
            vent |= self._trip(self.rotation, stamp_s)
        if self.obliquity.update(stamp_s, pos[4:5]):
            vent |= self._trip(self.obliquity, stamp_s)
        return vent

    def on_controller_status(self, stamp_s: float, controlling: bool, force_error_n: np.ndarray,
                             wall_s: float | None = None) -> bool:
        """Check one controller status: force tracking (only while armed and controlling).

        Args:
            stamp_s: stamp of the KinematicState it answers [s].
            controlling: the controller is not in its ``safe`` mode (valves in use).
            force_error_n: (10,) desired minus measured net cylinder force [N].

        Returns:
            True when this message vented the workcell.
        """
        s = self.streams['controller_status']
        self._seen(s, stamp_s, wall_s)
        self._advance(stamp_s)
        err = np.asarray(force_error_n, dtype=float)
        bad = N_CYL - int(np.count_nonzero(np.isfinite(err)))
        if s.nonfinite.update(stamp_s, bad, 'force_error_n'):
            return self._trip(s.nonfinite, stamp_s)
        if not (controlling and self.state is SafetyState.ARMED):
            # Valves closed / chambers venting: the error says nothing about the valves.
            self.force.clear()
            return False
        if self.force.update(stamp_s, err):
            return self._trip(self.force, stamp_s)
        return False

    def on_gait_phase(self, stamp_s: float, values: Iterable[float],
                      wall_s: float | None = None) -> bool:
        """Check one gait-phase message (replay liveness; its numbers must be finite).

        Args:
            stamp_s: stamp of the KinematicState it was computed from [s].
            values: its numeric fields (t_est, t_rep, error, speed, ...).

        Returns:
            True when this message vented the workcell.
        """
        s = self.streams['gait_phase']
        self._seen(s, stamp_s, wall_s)
        self._advance(stamp_s)
        bad = 0
        for v in values:
            if not math.isfinite(v):
                bad += 1
        if s.nonfinite.update(stamp_s, bad, 'phase/timer/error/speed'):
            return self._trip(s.nonfinite, stamp_s)
        return False

    # -- watchdogs --
    def _check_others(self, now_s: float) -> bool:
        vent = False
        for s in self.streams.values():
            if s.name == 'cylinder_states' or not s.received:
                continue
            if s.watchdog.set_age(now_s, now_s - s.last_stamp_s, s.last_stamp_s):
                vent |= self._trip(s.watchdog, now_s)
        return vent

    def check_watchdogs(self, now_s: float) -> bool:
        """Check every watched stream's age at ``now_s`` (from a timer on the node's clock).

        This catches a stream that stops while the clock runs on, including the plant's own
        cylinder states. Streams never received are unhealthy (arming is refused) but do not
        trip: the workcell starts vented.

        Returns:
            True when this check vented the workcell.
        """
        self._advance(now_s)
        vent = False
        now_s = self.now_s
        for s in self.streams.values():
            if not s.received:
                continue
            if s.watchdog.set_age(now_s, now_s - s.last_stamp_s, s.last_stamp_s):
                vent |= self._trip(s.watchdog, now_s)
        return vent

    def _time_went_back(self, stamp_s: float, jump_s: float) -> bool:
        """The plant's clock restarted: forget stream history (ages would be meaningless)."""
        mon = self.time_jump
        mon.fire(stamp_s, jump_s, f'time_jump: cylinder_states stamp went back by {jump_s:.4f} s '
                                  '(plant restarted?); stream history discarded')
        self.now_s = stamp_s
        for s in self.streams.values():
            s.last_stamp_s = -math.inf
            s.received = 0
        for m in self.monitors:
            if m is not mon:
                m.clear()
        return self._trip(mon, stamp_s)

    # -- writers of the command streams (checked by the node a few times a second) --
    def on_writers(self, now_s: float, problems: Sequence[str], most_writers: int) -> bool:
        """The node's latest look at the command streams' writers (``problems``: one phrase
        per stream with more than one). Returns True when this vented an armed workcell."""
        self._advance(now_s)
        before = self.writers.describe()
        if self.writers.update(self.now_s, problems, most_writers):
            return self._trip(self.writers, self.now_s)
        latched = self.latched
        if latched is not None and latched.name == SECOND_WRITER and self.writers.holds and \
                self.writers.describe() != before:
            # The same condition, better told: a writer's node name reaches the graph a moment
            # after its endpoint (the ROS discovery info trails the DDS one).
            self.latched = dataclasses.replace(latched, message=self.writers.describe())
            self.version += 1
        return False

    # -- switches, plant reset --
    def manual_vent(self, switch: str, now_s: float) -> bool:
        """A manual vent switch was pressed: vent now, latched.

        Returns:
            True when this vented an armed workcell (False if already vented; still latched).

        Raises:
            KeyError: unknown switch.
        """
        mon = self.switches[switch]
        self._advance(now_s)
        mon.fire(now_s, 1.0, f'{switch}: manual {switch.replace("_", " ")} switch pressed')
        return self._trip(mon, now_s)

    def plant_reset_done(self, success: bool, message: str, now_s: float) -> bool:
        """The plant answered the re-arm request (or it has no such service: success=True).

        Returns:
            True when a refusal vented the workcell again.
        """
        self._plant_reset_pending = False
        if success:
            return False
        self._advance(now_s)
        self.plant_reset.fire(now_s, 1.0, f'{PLANT_RESET_REFUSED}: the plant refused to re-arm: '
                                          f'{message}')
        return self._trip(self.plant_reset, now_s)

    # -- reset / arming --
    def blocking_reasons(self, now_s: float | None = None, wall_s: float | None = None) -> list[str]:
        """Why a reset would be refused right now (empty: it would be accepted).

        Every watched stream must have been received, be fresh (its stamp within the watchdog
        timeout of ``now_s``, and, if ``wall_s`` is given, arrived within ``arm_wall_timeout_s``
        of wall time, so a frozen lockstep graph cannot be armed), and its newest message must
        be finite; no monitor condition may hold, still be draining its fault counter, or have
        held within the last ``reset_clear_s`` (:meth:`Monitor.pending`).
        """
        now = self.now_s if now_s is None else max(now_s, self.now_s)
        clear = self.config.reset_clear_s
        reasons = []
        for s in self.streams.values():
            src = STREAM_SOURCE[s.name]
            if not s.received:
                reasons.append(f'no {s.name} received yet (is the {src} node running?)')
                continue
            age = now - s.last_stamp_s
            if age >= s.timeout_s - 1e-9:
                reasons.append(f'{s.name} stale: newest is {age:.4f} s old >= {s.timeout_s:.4f} s '
                               f'({src} heartbeat)')
            elif wall_s is not None and wall_s - s.last_wall_s > self.config.arm_wall_timeout_s:
                reasons.append(f'{s.name} not received for {wall_s - s.last_wall_s:.2f} s of wall '
                               f'time (graph stalled?)')
            nf = s.nonfinite
            if nf.pending(now, clear):
                reasons.append(nf.describe() if nf.holds else
                               f'{nf.name} held {now - nf.last_held_s:.3f} s ago (a reset '
                               f'needs {clear:.3f} s clear)')
        if self.writers.holds:
            reasons.append(self.writers.describe())
        for m in (self.redundancy, self.kin_invalid, self.pelvis_speed, self.pogo_speed,
                  self.rotation, self.obliquity, self.force, self.chamber, self.supply,
                  self.length, self.missed_cycles):
            if m.enabled and m.pending(now, clear):
                reasons.append(m.describe() if m.holds else
                               f'{m.name} held {now - m.last_held_s:.3f} s ago (a reset needs '
                               f'{clear:.3f} s clear): {m.describe()}')
        return reasons

    @property
    def fault_active(self) -> bool:
        """Some fault condition holds now (on the newest samples), or a stream is unhealthy."""
        return bool(self.blocking_reasons())

    def try_reset(self, now_s: float | None = None, wall_s: float | None = None) -> tuple[bool, str]:
        """Explicit reset/arm request.

        Returns:
            (accepted, message). Refused (nothing changes) with every reason while a fault
            condition holds or a watched stream is unhealthy. Accepted: the state becomes
            ARMED, the latched fault and every debounce counter are cleared, and the plant's
            re-arm is awaited (:meth:`plant_reset_done`) before ``plant_vented`` is checked.
        """
        if self.state is SafetyState.ARMED:
            return True, 'already armed'
        reasons = self.blocking_reasons(now_s, wall_s)
        if reasons:
            return False, 'reset refused: ' + '; '.join(reasons)
        if now_s is not None:
            self._advance(now_s)
        for m in self.monitors:
            m.clear()
        self.state = SafetyState.ARMED
        self._set_peak_tracking(True)
        self.latched = None
        self.vent_reason = ''
        self._plant_reset_pending = True
        self.version += 1
        return True, 'armed: every watched stream healthy, no fault condition'

    # -- reporting --
    def status_message(self) -> str:
        if self.state is SafetyState.ARMED:
            return 'armed'
        if self.latched is not None:
            return f'vented: {self.latched.message}'
        if self.vent_reason == 'start-up':
            return 'vented at start-up; call /safety/reset to arm once every stream is healthy'
        return f'vented ({self.vent_reason})'


#: Safety node parameters that are the node's (transport, timers), not the supervisor's.
NODE_ONLY_PARAMETERS = ('geometry_file', 'watchdog_check_period_s', 'diagnostics_period_s',
                        'diagnostics_warn_ratio')


def supervisor_config(p: Mapping[str, Any], geom: Geometry) -> SafetyConfig:
    """The supervisor's configuration from the safety node's parameter values (names as in
    config/safety.yaml; the node's own ones are left out): one definition for the node and the
    in-process runner. Raises ConfigError naming a bad value."""
    return SafetyConfig.from_mapping(
        {k: v for k, v in p.items() if k not in NODE_ONLY_PARAMETERS}, geom)


def config_from_file(path: str, node_name: str = 'safety') -> SafetyConfig:
    """The supervisor's configuration of a safety node started with ``--params-file path``:
    the file's ``/**`` then ``node_name`` section (as ROS applies them), defaults for what it
    leaves out, the geometry it names. For another node that must respect the same limits (the
    replay node's shaping). Raises ConfigError naming the file and the bad value."""
    data = load_yaml(path)
    values: dict[str, Any] = {}
    found = False
    for section in ('/**', node_name, f'/{node_name}'):
        block = data.get(section)
        if isinstance(block, dict) and isinstance(block.get('ros__parameters'), dict):
            values.update(block['ros__parameters'])
            found = True
    if not found:
        raise ConfigError(f'{path}: no {node_name}.ros__parameters (or /**) section')
    try:
        return supervisor_config(values, load_geometry(values.get('geometry_file',
                                                                  'geometry.yaml')))
    except ConfigError as exc:
        raise ConfigError(f'{path}: {exc}') from exc
