"""Assistance "only as needed": phase-scheduled PD gains and the assist-as-needed loop.

The paper's discussion names both as the next step it did not build (section V: "schedule the
PD gains as a function of the gait phase ... more lateral support during swing phase and/or
more rotational support at foot landing"; the stated objective, sections I and V, a robot that
assists "only as needed"). Both act through one per-axis multiplier of the controller's PD
gains (eq. (1), Table I), computed by the replay node for every reference it sends
(``ReferenceState.gain_scale_p`` / ``gain_scale_d``)::

    scale_i(T) = schedule_i(T) * level_i      clipped to [0, max_gain_scale]

* :class:`GainSchedule`: per axis, P and D multipliers at phase breakpoints, interpolated
  linearly and periodically. The phase is the replay's T_rep (the point of the reference being
  tracked; in synchronized replay it follows the walker's estimated phase T_est), measured from
  the reference's own origin (its lateral minimum, section II.E) or from its right heel strike
  (``origin: right_heel_strike``, the taught heel-strike phase; refused for a reference without
  one). A new schedule takes effect at a replay cycle boundary (T_rep wrapping), never within a
  cycle.
* :class:`AssistAsNeeded`: the error-based update with forgetting of Emken, Benitez and
  Reinkensmeyer (2007, "Human-robot cooperative movement training: learning a novel sensory
  motor transformation during walking with robotic assistance-as-needed", J NeuroEng Rehabil
  4:8), once per replay cycle i and per adapting axis::

      a_{i+1} = clip(f a_i + g max(0, e_i - e_tol), a_min, a_max)

  e_i the cycle's RMS shape error of the axis relative to the reference's half-range on that
  axis: the measured pose against the reference at the phase the estimator places the walker
  (eq. (2)'s best match, T_est), so a timing lag, which the synchronization corrects, is not
  counted as a shortfall of the person's; f < 1 the forgetting factor that hands the work back
  to the person when they need no help; g the error gain; e_tol a tolerance for the
  cycle-to-cycle variability of a person's own pattern (a few % of the half-range in healthy
  gait), which is no need for help (a dead zone, as in the assist-as-needed controllers of
  Wolbrecht et al. 2008). At equilibrium ``a = g (e - e_tol) / (1 - f)``: the robot's
  stiffness grows with the error it leaves, until the error it leaves is small. ``fixed`` keeps ``a = a_0`` (the error is still
  measured and published, the comparison of the two). Reset to ``a_0`` on a vent and when a
  replay starts.

Hot path (500 Hz, :meth:`GainSchedule.evaluate`, :meth:`AssistAsNeeded.accumulate`): scalar
arithmetic and a handful of numpy calls on preallocated arrays.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pam_pogo_core.config import load_yaml, resolve
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_TASK, TASK_AXIS_NAMES

ASSIST_MODES = ('fixed', 'adaptive')
ORIGINS = ('reference', 'right_heel_strike')
#: The name of "no schedule" (every multiplier 1), also what an empty request means.
CONSTANT = 'constant'


@dataclass(frozen=True)
class GainSchedule:
    """Per-axis P and D gain multipliers over the gait cycle (module docstring).

    Attributes:
        name: the schedule's name in the schedules file.
        phases: (n,) breakpoints in [0, 1), increasing [cycles].
        p, d: (n, 9) multipliers at the breakpoints, task-axis order [1].
        origin: ``reference`` (phase 0 = the reference's lateral minimum) or
            ``right_heel_strike`` (phase 0 = the reference's right heel strike).
        description: what the schedule is for.
    """

    name: str
    phases: np.ndarray
    p: np.ndarray
    d: np.ndarray
    origin: str = 'reference'
    description: str = ''

    def __post_init__(self) -> None:
        phases = np.asarray(self.phases, dtype=float).reshape(-1)
        p = np.asarray(self.p, dtype=float).reshape(-1, N_TASK)
        d = np.asarray(self.d, dtype=float).reshape(-1, N_TASK)
        where = f'gain schedule {self.name!r}'
        if phases.size < 1 or p.shape[0] != phases.size or d.shape[0] != phases.size:
            raise ConfigError(f'{where}: needs one row of P and D multipliers per breakpoint')
        if not (np.all(np.isfinite(phases)) and phases[0] >= 0.0 and phases[-1] < 1.0
                and np.all(np.diff(phases) > 0)):
            raise ConfigError(f'{where}: phases must increase within [0, 1), got '
                              f'{phases.tolist()}')
        for label, m in (('p', p), ('d', d)):
            if not (np.all(np.isfinite(m)) and np.all(m >= 0)):
                raise ConfigError(f'{where}: {label} multipliers must be finite and >= 0')
        if self.origin not in ORIGINS:
            raise ConfigError(f'{where}: origin must be one of {", ".join(ORIGINS)}, got '
                              f'{self.origin!r}')
        object.__setattr__(self, 'phases', phases)
        object.__setattr__(self, 'p', p)
        object.__setattr__(self, 'd', d)
        # Periodic interpolation table: the first breakpoint repeated one cycle later.
        object.__setattr__(self, '_knots', np.append(phases, phases[0] + 1.0).tolist())
        rows_p, rows_d = np.vstack([p, p[:1]]), np.vstack([d, d[:1]])
        object.__setattr__(self, '_rows_p', rows_p)
        object.__setattr__(self, '_rows_d', rows_d)
        # Per segment: the change to the next breakpoint (the interpolation allocates nothing).
        object.__setattr__(self, '_step_p', np.diff(rows_p, axis=0))
        object.__setattr__(self, '_step_d', np.diff(rows_d, axis=0))

    @classmethod
    def constant(cls) -> 'GainSchedule':
        return cls(CONSTANT, np.zeros(1), np.ones((1, N_TASK)), np.ones((1, N_TASK)),
                   description='the configured gains at every phase')

    @property
    def peak(self) -> float:
        """The largest multiplier anywhere in the cycle."""
        return float(max(self.p.max(), self.d.max()))

    def evaluate(self, phase: float, out_p: np.ndarray, out_d: np.ndarray) -> None:
        """Multipliers at ``phase`` [cycles, measured from the schedule's origin] into the
        (9,) outputs: linear between breakpoints, periodic."""
        knots = self._knots
        t = phase % 1.0
        if t < knots[0]:
            t += 1.0
        i = bisect.bisect_right(knots, t) - 1
        if i >= len(knots) - 1:
            i = len(knots) - 2
        w = (t - knots[i]) / (knots[i + 1] - knots[i])
        np.multiply(self._step_p[i], w, out=out_p)
        out_p += self._rows_p[i]
        np.multiply(self._step_d[i], w, out=out_d)
        out_d += self._rows_d[i]

    def table(self) -> dict[str, Any]:
        """The schedule as plain lists (for the AssistState message and reports)."""
        return {'name': self.name, 'origin': self.origin, 'phases': self.phases.tolist(),
                'p': self.p.ravel().tolist(), 'd': self.d.ravel().tolist()}


def _axis_rows(data: Any, phases: int, where: str) -> np.ndarray:
    """``{axis name: [multiplier per breakpoint]}`` -> (phases, 9), 1 for axes not named."""
    rows = np.ones((phases, N_TASK))
    if data is None:
        return rows
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping of axis name to multipliers')
    for axis, values in data.items():
        if axis not in TASK_AXIS_NAMES:
            raise ConfigError(f'{where}: unknown axis {axis!r}; one of '
                              f'{", ".join(TASK_AXIS_NAMES)}')
        if isinstance(values, (int, float)):
            values = [values] * phases
        try:
            v = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f'{where}.{axis}: expected numbers') from exc
        if v.size != phases:
            raise ConfigError(f'{where}.{axis}: {v.size} multipliers for {phases} phases')
        rows[:, TASK_AXIS_NAMES.index(axis)] = v
    return rows


def schedule_from_mapping(name: str, data: Any, where: str) -> GainSchedule:
    """One schedule of the schedules file (format: config/gain_schedules.yaml)."""
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping')
    unknown = set(data) - {'description', 'origin', 'phases', 'p', 'd'}
    if unknown:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown)}')
    if 'phases' not in data:
        raise ConfigError(f'{where}: missing key \'phases\'')
    try:
        phases = np.asarray(data['phases'], dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'{where}.phases: expected a list of numbers') from exc
    p = _axis_rows(data.get('p'), phases.size, f'{where}.p')
    # D follows P unless given: the damping keeps its ratio to the stiffness's square root
    # only approximately, but a schedule that names one gain means both by default.
    d = _axis_rows(data['d'], phases.size, f'{where}.d') if 'd' in data else p.copy()
    try:
        return GainSchedule(name, phases, p, d, origin=str(data.get('origin', 'reference')),
                            description=str(data.get('description', '')))
    except ConfigError as exc:
        raise ConfigError(f'{where}: {exc}') from exc


def load_schedules(path: Path | str) -> dict[str, GainSchedule]:
    """The schedules of a file, by name, with ``constant`` always among them.

    Raises:
        ConfigError: unreadable file or a bad schedule, naming it and the key.
    """
    p = resolve(path)
    data = load_yaml(p)
    table = data.get('schedules')
    if not isinstance(table, dict):
        raise ConfigError(f'{p}: expected a mapping "schedules: {{name: schedule}}"')
    out = {CONSTANT: GainSchedule.constant()}
    for name, entry in table.items():
        if name == CONSTANT:
            raise ConfigError(f'{p}: schedules.{CONSTANT} is built in (every multiplier 1)')
        out[str(name)] = schedule_from_mapping(str(name), entry, f'{p}: schedules.{name}')
    return out


@dataclass(frozen=True)
class AssistSettings:
    """The assist-as-needed update's constants (replay node parameters ``assist_*``).

    Attributes:
        forgetting: f in (0, 1] per cycle.
        error_gain: g >= 0 per unit relative error.
        error_tolerance: e_tol >= 0, relative error that needs no help.
        initial_level: a_0, the level a replay starts at (1 = the configured gains).
        min_level, max_level: the level's bounds.
        axes: (9,) True for the axes whose level adapts (the others stay at a_0).
    """

    forgetting: float = 0.9
    error_gain: float = 1.0
    error_tolerance: float = 0.03
    initial_level: float = 1.0
    min_level: float = 0.0
    max_level: float = 2.0
    axes: tuple[bool, ...] = (False, True, False, True, True, True, True, True, True)

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise ConfigError(f'assist_forgetting must be in (0, 1], got {self.forgetting}')
        if not (math.isfinite(self.error_gain) and self.error_gain >= 0.0):
            raise ConfigError(f'assist_error_gain must be finite and >= 0, got '
                              f'{self.error_gain}')
        if not (math.isfinite(self.error_tolerance) and self.error_tolerance >= 0.0):
            raise ConfigError(f'assist_error_tolerance must be finite and >= 0, got '
                              f'{self.error_tolerance}')
        if not 0.0 <= self.min_level <= self.initial_level <= self.max_level < math.inf:
            raise ConfigError('assist levels must satisfy 0 <= assist_min_level <= '
                              'assist_initial_level <= assist_max_level (finite), got '
                              f'{self.min_level}, {self.initial_level}, {self.max_level}')
        if len(self.axes) != N_TASK or not any(self.axes):
            raise ConfigError(f'assist_axes needs {N_TASK} flags, at least one true')


@dataclass
class CycleReport:
    """What one finished replay cycle told the assistance (published as AssistState)."""

    cycle: int = 0
    samples: int = 0
    error: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    pattern_error: float = 0.0
    level: np.ndarray = field(default_factory=lambda: np.ones(N_TASK))


class AssistAsNeeded:
    """The per-cycle level update (module docstring) and its per-step error accumulator."""

    def __init__(self, settings: AssistSettings) -> None:
        self.settings = settings
        self.mode = 'fixed'
        self.level = np.full(N_TASK, settings.initial_level)
        self._sq = np.zeros(N_TASK)
        self._diff = np.zeros(N_TASK)
        self._inv_amp = np.zeros(N_TASK)
        self._active = np.zeros(N_TASK, dtype=bool)
        self._n = 0
        self.cycles = 0
        self.report = CycleReport()

    def replace_settings(self, settings: AssistSettings) -> None:
        """New constants: an adapting axis keeps its level, clipped into the new bounds; the
        others (and every axis in ``fixed``) take the new a_0."""
        self.settings = settings
        np.clip(self.level, settings.min_level, settings.max_level, out=self.level)
        fixed = ~np.asarray(settings.axes, dtype=bool)
        if self.mode != 'adaptive':
            fixed[:] = True
        self.level[fixed] = settings.initial_level

    def reset(self) -> None:
        """Back to a_0 with no cycle measured (a vent, a replay starting)."""
        self.level[:] = self.settings.initial_level
        self._sq[:] = 0.0
        self._n = 0
        self.cycles = 0

    def set_axes(self, amplitude: np.ndarray, replayed: np.ndarray) -> None:
        """The reference's half-range per axis (9,) and which axes are under position control:
        the error is measured relative to it on the axes that are replayed and carry a signal."""
        amp = np.asarray(amplitude, dtype=float)[:N_TASK]
        self._active[:] = np.asarray(replayed, dtype=bool) & (amp > 1e-9)
        self._inv_amp[:] = 0.0
        np.divide(1.0, amp, out=self._inv_amp, where=self._active)

    def accumulate(self, position: np.ndarray, reference: np.ndarray) -> None:
        """One step's tracking error (measured minus reference position, (9,))."""
        d = self._diff
        np.subtract(position, reference, out=d)
        d *= self._inv_amp
        d *= d
        self._sq += d
        self._n += 1

    def end_cycle(self) -> CycleReport:
        """Close the cycle: its errors, then the update of the adapting axes."""
        rep = self.report
        s = self.settings
        n = self._n
        rep.cycle = self.cycles
        rep.samples = n
        if n > 0:
            np.sqrt(self._sq / n, out=rep.error)
        else:
            rep.error[:] = 0.0
        rep.error[~self._active] = 0.0
        # The walker's pattern error: over the axes the assistance acts on (forward and
        # vertical move a few mm, their relative error is mostly sensor noise).
        adapt = self._active & np.asarray(s.axes, dtype=bool)
        scored = adapt if adapt.any() else self._active
        rep.pattern_error = float(np.sqrt(np.mean(rep.error[scored] ** 2))) if scored.any() \
            else 0.0
        if self.mode == 'adaptive' and n > 0:
            excess = np.maximum(rep.error - s.error_tolerance, 0.0)
            new = s.forgetting * self.level + s.error_gain * excess
            np.clip(new, s.min_level, s.max_level, out=new)
            self.level[adapt] = new[adapt]
        rep.level[:] = self.level
        self._sq[:] = 0.0
        self._n = 0
        self.cycles += 1
        return rep

    def mean_level(self) -> float:
        """Mean level over the adapting axes that are replayed (a_0 when none is)."""
        adapt = self._active & np.asarray(self.settings.axes, dtype=bool)
        return float(self.level[adapt].mean()) if adapt.any() else float(self.level.mean())
