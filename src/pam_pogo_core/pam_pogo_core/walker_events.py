"""Scripted events of the simulated person during a run: fatigue and trips (ROS-free).

A walker (:mod:`pam_pogo_core.walker`) is the same person from the first step to the last. Real
sessions are not: strength fades over minutes of walking and comes back after a rest, and after a
trip a person takes a few quick steps (paper section V). A scenario file
(``config/scenarios/*.yaml``) scripts such events; the plant plays it
(:meth:`pam_pogo_sim.physics.Plant.set_scenario`, node parameter ``walker.scenario_file``), its
clock counting from the moment it is set::

    fatigue:              # optional: strength fading over minutes, and coming back
      start_s: 20.0       # >= 0
      fade_s: 120.0       # > 0: linear fade of the strength factor from 1 to strength_ratio
      hold_s: 30.0        # >= 0
      recover_s: 60.0     # >= 0 (0: stays faded); linear back to 1
      strength_ratio: 0.4 # (0, 1]
    trips:                # optional list: a few quick steps each
      - at_s: 45.0
        cycles: 2         # integer >= 1: gait cycles of the walker (walker.cycles) spent quick
        cadence_factor: 1.5   # (1, 2]: multiplies the walker's cadence meanwhile

* Fatigue multiplies the subject's strength (1 - impairment) by the piecewise-linear factor of
  :meth:`WalkerScenario.strength_factor` (:meth:`pam_pogo_core.walker.Walker.set_strength_factor`):
  muscle stiffness, damping and drive follow it as they follow the impairment.
* A trip multiplies the walker's cadence (on top of the user's ``cadence_scale``) by
  ``cadence_factor`` from ``at_s`` until the walker has completed ``cycles`` more gait cycles (the
  first one the rest of the cycle the trip came in). A trip due while another one runs takes
  over: its factor, its cycles counted from then.

A scenario needs at least one of the two; unknown keys are refused by name.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from pam_pogo_core.config import load_yaml, require, require_number, resolve
from pam_pogo_core.errors import ConfigError

_TOP_KEYS = ('fatigue', 'trips')
_FATIGUE_KEYS = ('start_s', 'fade_s', 'hold_s', 'recover_s', 'strength_ratio')
_TRIP_KEYS = ('at_s', 'cycles', 'cadence_factor')
_MAX_CADENCE_FACTOR = 2.0


@dataclass(frozen=True)
class Fatigue:
    """Strength fading linearly from 1 to ``strength_ratio`` and back (times in s from the
    scenario's start; ``recover_s`` 0: no recovery within the run)."""

    start_s: float
    fade_s: float
    hold_s: float
    recover_s: float
    strength_ratio: float

    def factor(self, t: float) -> float:
        """Strength factor at ``t`` seconds: exactly 1 before the start and after the recovery,
        exactly ``strength_ratio`` during the hold (plain float arithmetic, no allocation)."""
        u = t - self.start_s
        if u <= 0.0:
            return 1.0
        drop = 1.0 - self.strength_ratio
        if u < self.fade_s:
            return 1.0 - drop * (u / self.fade_s)
        u -= self.fade_s
        if u < self.hold_s or self.recover_s == 0.0:
            return self.strength_ratio
        u -= self.hold_s
        if u < self.recover_s:
            return self.strength_ratio + drop * (u / self.recover_s)
        return 1.0


@dataclass(frozen=True)
class Trip:
    """After a trip at ``at_s``: ``cycles`` gait cycles at ``cadence_factor`` times the cadence."""

    at_s: float
    cycles: int
    cadence_factor: float


@dataclass(frozen=True)
class WalkerScenario:
    """Scripted walker events of one run (module docstring); trips in time order."""

    fatigue: Fatigue | None = None
    trips: tuple[Trip, ...] = ()
    source: str = ''

    def __post_init__(self) -> None:
        if self.fatigue is None and not self.trips:
            raise ConfigError(f'{self.source or "scenario"}: a scenario needs fatigue or trips')

    def strength_factor(self, t: float) -> float:
        """Factor on the subject's strength at ``t`` seconds since the scenario was set."""
        return 1.0 if self.fatigue is None else self.fatigue.factor(t)

    def is_plateau(self, factor: float) -> bool:
        """Whether ``factor`` is a value the fatigue settles at (1, or the held ratio): the
        plant applies those exactly, smaller changes than its update threshold included."""
        return factor == 1.0 or (self.fatigue is not None
                                 and factor == self.fatigue.strength_ratio)


def _mapping(data: Any, where: str, keys: tuple[str, ...]) -> dict:
    if not isinstance(data, dict):
        raise ConfigError(f'{where}: expected a mapping with {", ".join(keys)}')
    unknown = set(data) - set(keys)
    if unknown:
        raise ConfigError(f'{where}: unknown keys {sorted(unknown)}; known: {list(keys)}')
    return data


def _fatigue(data: Any, name: str) -> Fatigue:
    where = f'{name}: fatigue'
    d = _mapping(data, where, _FATIGUE_KEYS)
    v = {k: require_number(d, k, where) for k in _FATIGUE_KEYS}
    for k in ('start_s', 'hold_s', 'recover_s'):
        if v[k] < 0.0:
            raise ConfigError(f'{name}: fatigue.{k} must be >= 0, got {v[k]}')
    if v['fade_s'] <= 0.0:
        raise ConfigError(f'{name}: fatigue.fade_s must be positive, got {v["fade_s"]}')
    if not 0.0 < v['strength_ratio'] <= 1.0:
        raise ConfigError(f'{name}: fatigue.strength_ratio must be in (0, 1], got '
                          f'{v["strength_ratio"]}')
    return Fatigue(**v)


def _trip(data: Any, name: str, i: int) -> Trip:
    where = f'{name}: trips[{i}]'
    d = _mapping(data, where, _TRIP_KEYS)
    at_s = require_number(d, 'at_s', where)
    if at_s < 0.0:
        raise ConfigError(f'{name}: trips[{i}].at_s must be >= 0, got {at_s}')
    cycles = require(d, 'cycles', where)
    if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
        raise ConfigError(f'{name}: trips[{i}].cycles must be an integer >= 1, got {cycles!r}')
    factor = require_number(d, 'cadence_factor', where)
    if not 1.0 < factor <= _MAX_CADENCE_FACTOR:
        raise ConfigError(f'{name}: trips[{i}].cadence_factor must be in '
                          f'(1, {_MAX_CADENCE_FACTOR}], got {factor}')
    return Trip(at_s, cycles, factor)


def load_scenario(path: Path | str) -> WalkerScenario:
    """Load and validate a scenario file (module docstring; names resolve as the other
    config files do, :func:`pam_pogo_core.config.resolve`: ``scenarios/fatigue.yaml``).

    Raises:
        ConfigError: a missing, unknown or invalid key, naming the file and the key.
    """
    p = resolve(path)
    name = p.name
    try:
        empty = p.is_file() and yaml.safe_load(p.read_text(encoding='utf-8')) is None
    except yaml.YAMLError:
        empty = False                       # load_yaml says what is wrong with it
    if empty:
        raise ConfigError(f'{name}: a scenario needs fatigue or trips (the file is empty)')
    data = load_yaml(p)
    unknown = set(data) - set(_TOP_KEYS)
    if unknown:
        raise ConfigError(f'{name}: unknown keys {sorted(unknown)}; known: {list(_TOP_KEYS)}')
    if not any(k in data for k in _TOP_KEYS):
        raise ConfigError(f'{name}: a scenario needs fatigue or trips')
    fatigue = _fatigue(data['fatigue'], name) if 'fatigue' in data else None
    trips_data = data.get('trips', [])
    if not isinstance(trips_data, list):
        raise ConfigError(f'{name}: trips: expected a list of trips (at_s, cycles, '
                          'cadence_factor)')
    trips = sorted((_trip(t, name, i) for i, t in enumerate(trips_data)), key=lambda t: t.at_s)
    return WalkerScenario(fatigue=fatigue, trips=tuple(trips), source=name)
