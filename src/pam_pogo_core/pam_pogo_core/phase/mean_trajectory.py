"""The mean gait cycle x_d(T) and its file format (Aoyagi et al. 2007, section II.D).

:class:`MeanTrajectory` is the mean reference with period T0, uniformly sampled in normalized
time T in [0, 1), starting at the lateral minimum (:mod:`pam_pogo_core.gait_cycles`): a taught
one (:mod:`pam_pogo_core.phase.teach`), a planned one (:meth:`MeanTrajectory.from_positions`)
or one loaded from its ``.npz`` file (:meth:`MeanTrajectory.save` / :meth:`MeanTrajectory.load`).
Its midrange and amplitude normalize the state of eq. (2) (section II.E).

Also the layout of the 18-D state (the nine task axes of ``geometry.TASK_AXIS_NAMES`` and their
velocities) that the rest of :mod:`pam_pogo_core.phase` shares.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_TASK, POGO_AXES, TASK_AXIS_NAMES, TASK_AXIS_UNITS

N_STATE = 2 * N_TASK
STATE_NAMES = TASK_AXIS_NAMES + tuple(f'{n}_velocity' for n in TASK_AXIS_NAMES)
FORMAT_VERSION = 1
PAM_STATE = np.r_[0:5, 9:14]
POGO_STATE = np.r_[5:9, 14:18]
MIN_SAMPLES = 20
# Signals whose half-range is below these are constant for eq. (2): dividing by their amplitude
# would only amplify sensor noise, so they get zero weight (per unit: m, rad, m/s, rad/s).
_MIN_POSITION_AMPLITUDE = 1e-4
_MIN_VELOCITY_AMPLITUDE = 1e-3
_PERIOD_LIMITS_S = (0.2, 10.0)


class MeanTrajectoryError(ConfigError):
    """A mean-trajectory file or array that is not a usable reference."""



# ---------------------------------------------------------------------------------------------
# Mean trajectory
# ---------------------------------------------------------------------------------------------
@dataclass
class MeanTrajectory:
    """The mean gait cycle x_d(T), uniformly sampled in normalized time T = k / N, k < N.

    Attributes:
        position: (N, 9) mean task position, axes of ``TASK_AXIS_NAMES`` [m or rad].
        velocity: (N, 9) d/dt of the mean position at the nominal speed 1/T0 [m/s or rad/s].
        period_s: T0, the mean cycle period [s].
        cycles: number of gait cycles averaged (0 for a planned pattern).
        has_pogo: axes 5..8 were taught with POGO attached (else they are not a reference).
        source: "teach", the file it was loaded from, or "planner".
        heel_strike_phase: mean T of the right-heel rising edge (for the footswitch baseline),
            NaN when unknown (planned patterns, teaches without footswitches) [1].
        created: ISO-8601 UTC time it was computed.
    """

    position: np.ndarray
    velocity: np.ndarray
    period_s: float
    cycles: int = 0
    has_pogo: bool = False
    source: str = 'teach'
    heel_strike_phase: float = float('nan')
    created: str = field(default_factory=lambda: time.strftime('%Y-%m-%dT%H:%M:%SZ',
                                                               time.gmtime()))

    def __post_init__(self) -> None:
        self.position = np.array(self.position, dtype=float)
        self.velocity = np.array(self.velocity, dtype=float)
        n = self.position.shape[0] if self.position.ndim == 2 else 0
        if self.position.ndim != 2 or self.position.shape[1] != N_TASK:
            raise MeanTrajectoryError(f'position must be (N, {N_TASK}), got {self.position.shape}')
        if self.velocity.shape != self.position.shape:
            raise MeanTrajectoryError(f'velocity must have the shape of position {self.position.shape},'
                                      f' got {self.velocity.shape}')
        if n < MIN_SAMPLES:
            raise MeanTrajectoryError(f'need at least {MIN_SAMPLES} samples per cycle, got {n}')
        if not (np.all(np.isfinite(self.position)) and np.all(np.isfinite(self.velocity))):
            raise MeanTrajectoryError('position and velocity must be finite')
        self.period_s = float(self.period_s)
        lo, hi = _PERIOD_LIMITS_S
        if not (math.isfinite(self.period_s) and lo <= self.period_s <= hi):
            raise MeanTrajectoryError(f'period_s={self.period_s} outside [{lo}, {hi}] s')
        self.cycles = int(self.cycles)
        if self.cycles < 0:
            raise MeanTrajectoryError('cycles must be non-negative')
        self.has_pogo = bool(self.has_pogo)
        self.source = str(self.source)
        self.heel_strike_phase = float(self.heel_strike_phase)
        if math.isfinite(self.heel_strike_phase) and not 0.0 <= self.heel_strike_phase < 1.0:
            raise MeanTrajectoryError(f'heel_strike_phase={self.heel_strike_phase} not in [0, 1)')

    # -- derived quantities --
    @property
    def samples(self) -> int:
        return int(self.position.shape[0])

    @property
    def nominal_speed(self) -> float:
        """f0 = 1 / T0 [1/s]."""
        return 1.0 / self.period_s

    @property
    def state(self) -> np.ndarray:
        """(N, 18) positions followed by velocities: x_d(T) of eq. (2)."""
        return np.hstack([self.position, self.velocity])

    @property
    def midrange(self) -> np.ndarray:
        """(18,) (max + min) / 2 of each signal: the offset of the normalized state (II.E)."""
        s = self.state
        return 0.5 * (s.max(axis=0) + s.min(axis=0))

    @property
    def amplitude(self) -> np.ndarray:
        """(18,) (max - min) / 2 of each signal: the scale of the normalized state (II.E)."""
        s = self.state
        return 0.5 * (s.max(axis=0) - s.min(axis=0))

    @property
    def peak_velocity(self) -> np.ndarray:
        """(9,) largest |velocity| of each task axis over the cycle, at the nominal speed."""
        return np.abs(self.velocity).max(axis=0)

    def signal_mask(self) -> np.ndarray:
        """(18,) signals that carry a reference: not constant, and POGO only if taught."""
        amp = self.amplitude
        mask = np.concatenate([amp[:N_TASK] > _MIN_POSITION_AMPLITUDE,
                               amp[N_TASK:] > _MIN_VELOCITY_AMPLITUDE])
        if not self.has_pogo:
            mask[POGO_STATE] = False
        return mask

    # -- constructors --
    @classmethod
    def from_positions(cls, position: np.ndarray, period_s: float, *, source: str = 'planner',
                       has_pogo: bool = False, cycles: int = 0,
                       heel_strike_phase: float = float('nan')) -> 'MeanTrajectory':
        """Build a reference from one periodic cycle of positions (a planned pattern).

        The velocity is the periodic central difference of the positions at the nominal speed.

        Args:
            position: (N, 9) one cycle, uniformly sampled in T = k / N (the sample at T = 1 is
                not repeated).
            period_s: T0 [s].
        """
        p = np.asarray(position, dtype=float)
        if p.ndim != 2 or p.shape[1] != N_TASK or p.shape[0] < MIN_SAMPLES:
            raise MeanTrajectoryError(f'position must be (N >= {MIN_SAMPLES}, {N_TASK}), got {p.shape}')
        n = p.shape[0]
        vel = (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0)) * (0.5 * n / float(period_s))
        return cls(p, vel, period_s, cycles=cycles, has_pogo=has_pogo, source=source,
                   heel_strike_phase=heel_strike_phase)

    def resampled(self, samples: int) -> 'MeanTrajectory':
        """The same cycle at another number of samples (periodic linear interpolation)."""
        pos = _periodic_resample(self.position, samples)
        vel = _periodic_resample(self.velocity, samples)
        return MeanTrajectory(pos, vel, self.period_s, self.cycles, self.has_pogo, self.source,
                              self.heel_strike_phase, self.created)

    def with_pogo_from(self, other: 'MeanTrajectory') -> 'MeanTrajectory':
        """This trajectory's PAM axes with ``other``'s taught POGO axes (a PAM-only re-teach).

        Both start at their lateral minimum, so the normalized time of the two agrees; the POGO
        velocities are rescaled from ``other``'s period to this one.
        """
        if not other.has_pogo:
            raise MeanTrajectoryError('the other trajectory has no taught POGO axes')
        o = other.resampled(self.samples) if other.samples != self.samples else other
        pos = self.position.copy()
        vel = self.velocity.copy()
        pos[:, POGO_AXES] = o.position[:, POGO_AXES]
        vel[:, POGO_AXES] = o.velocity[:, POGO_AXES] * (other.period_s / self.period_s)
        return MeanTrajectory(pos, vel, self.period_s, self.cycles, True, self.source,
                              self.heel_strike_phase, self.created)

    # -- files --
    def save(self, path: Path | str, *, overwrite: bool = False) -> Path:
        """Write the trajectory to ``path`` as a NumPy ``.npz`` (no pickles).

        Stored: ``version``, ``position``, ``velocity``, ``period_s``, ``cycles``, ``has_pogo``,
        ``source``, ``heel_strike_phase``, ``created``, ``axis_names``, ``axis_units``. The file
        appears atomically (a crash leaves no half-written file).

        Raises:
            MeanTrajectoryError: the file exists (and not ``overwrite``) or cannot be written.
        """
        p = Path(path).expanduser()
        if p.suffix != '.npz':
            raise MeanTrajectoryError(f'{p}: a mean-trajectory file must end in .npz')
        if p.exists() and not overwrite:
            raise MeanTrajectoryError(f'{p} exists; refusing to overwrite it (choose another name)')
        if not p.parent.is_dir():
            raise MeanTrajectoryError(f'{p.parent} is not a directory')
        try:
            fd, tmp = tempfile.mkstemp(prefix='.' + p.name, suffix='.tmp', dir=p.parent)
        except OSError as exc:
            raise MeanTrajectoryError(f'cannot write in {p.parent}: {exc}') from exc
        try:
            with os.fdopen(fd, 'wb') as f:
                np.savez(f, version=np.int64(FORMAT_VERSION), position=self.position,
                         velocity=self.velocity, period_s=np.float64(self.period_s),
                         cycles=np.int64(self.cycles), has_pogo=np.bool_(self.has_pogo),
                         source=np.str_(self.source),
                         heel_strike_phase=np.float64(self.heel_strike_phase),
                         created=np.str_(self.created),
                         axis_names=np.array(TASK_AXIS_NAMES), axis_units=np.array(TASK_AXIS_UNITS))
                f.flush()
                os.fsync(f.fileno())
            if overwrite:
                os.replace(tmp, p)
            else:
                os.link(tmp, p)   # fails if someone created p meanwhile: never clobber
                os.unlink(tmp)
        except FileExistsError as exc:
            os.unlink(tmp)
            raise MeanTrajectoryError(f'{p} exists; refusing to overwrite it') from exc
        except OSError as exc:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise MeanTrajectoryError(f'cannot write {p}: {exc}') from exc
        return p

    @classmethod
    def load(cls, path: Path | str) -> 'MeanTrajectory':
        """Read and validate a file written by :meth:`save`.

        Raises:
            MeanTrajectoryError: missing file, not an .npz, missing or malformed fields, a newer
                format version, axes that are not ``TASK_AXIS_NAMES`` / ``TASK_AXIS_UNITS``.
        """
        p = Path(path).expanduser()
        if not p.is_file():
            raise MeanTrajectoryError(f'{p}: no such file')
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise MeanTrajectoryError(f'{p}: not a mean-trajectory .npz file ({exc})') from exc
        required = ('version', 'position', 'velocity', 'period_s', 'axis_names', 'axis_units')
        missing = [k for k in required if k not in data]
        if missing:
            raise MeanTrajectoryError(f'{p}: missing fields {missing}')
        try:
            version = int(data['version'])
        except (TypeError, ValueError) as exc:
            raise MeanTrajectoryError(f'{p}: bad version field') from exc
        if version > FORMAT_VERSION or version < 1:
            raise MeanTrajectoryError(f'{p}: format version {version} not supported '
                                      f'(this software reads 1..{FORMAT_VERSION})')
        names = tuple(str(s) for s in np.atleast_1d(data['axis_names']))
        units = tuple(str(s) for s in np.atleast_1d(data['axis_units']))
        if names != TASK_AXIS_NAMES:
            raise MeanTrajectoryError(f'{p}: axes {names} are not the workcell axes {TASK_AXIS_NAMES}')
        if units != TASK_AXIS_UNITS:
            raise MeanTrajectoryError(f'{p}: axis units {units} are not {TASK_AXIS_UNITS}')
        try:
            traj = cls(data['position'], data['velocity'], float(data['period_s']),
                       cycles=int(data.get('cycles', 0)),
                       has_pogo=bool(data.get('has_pogo', False)),
                       source=str(p),
                       heel_strike_phase=float(data.get('heel_strike_phase', float('nan'))),
                       created=str(data.get('created', '')))
        except MeanTrajectoryError as exc:
            raise MeanTrajectoryError(f'{p}: {exc}') from exc
        except (TypeError, ValueError) as exc:
            raise MeanTrajectoryError(f'{p}: malformed field ({exc})') from exc
        return traj


def _periodic_resample(x: np.ndarray, samples: int) -> np.ndarray:
    n = x.shape[0]
    q = np.arange(samples) * (n / samples)
    i0 = np.floor(q).astype(int) % n
    w = (q - np.floor(q))[:, None]
    return x[i0] * (1.0 - w) + x[(i0 + 1) % n] * w

