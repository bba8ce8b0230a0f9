"""Sensor models of the plant: potentiometers, pressure transducers, footswitches.

Typical values (datasheet-typical, chosen): linear potentiometers read through a 12-bit ADC
over the cylinder stroke (73 um steps on the PAM's 0.30 m stroke) with 0.05 mm RMS noise;
absolute pressure transducers 0-700 kPa through a 12-bit ADC (171 Pa steps) with 300 Pa RMS
noise. Footswitches are heel contact switches: the paper notes they "sometimes provide
unreliable signals" (sections I, II.D); glitches arrive as a Poisson process at
``footswitch_glitch_rate_hz``, each either a spurious short toggle of one switch (10-60 ms) or a
missed strike (one switch stays open for a whole stance).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pam_pogo_core.geometry import Geometry

_TOGGLE_MIN_S = 0.010
_TOGGLE_MAX_S = 0.060


@dataclass
class SensorSettings:
    """Noise and quantization of the cylinder sensors."""

    length_noise_sd_m: float = 5.0e-5
    pressure_noise_sd_pa: float = 300.0
    length_adc_bits: int = 12
    pressure_adc_bits: int = 12
    pressure_full_scale_pa: float = 700000.0   # absolute


class CylinderSensors:
    """Potentiometer lengths and chamber pressures with noise and quantization (vectorized).

    Args:
        geom: geometry (cylinder strokes).
        rng: the plant's random generator.
        settings: noise and ADC settings (read at every sample, so they can change at runtime).
    """

    def __init__(self, geom: Geometry, rng: np.random.Generator, settings: SensorSettings) -> None:
        self.rng = rng
        self.settings = settings
        self.min_length = geom.min_length_m
        self.stroke = geom.max_length_m - geom.min_length_m
        n = self._n = geom.min_length_m.size
        # One pipeline over [length - min (n), p_a (n), p_b (n)]: fewer, larger numpy calls.
        self._x = np.zeros(3 * n)
        self._noise = np.zeros(3 * n)
        self._sd = np.zeros(3 * n)
        self._q = np.zeros(3 * n)
        self._inv_q = np.zeros(3 * n)
        self._top = np.zeros(3 * n)
        self.configure()

    def configure(self) -> None:
        """Recompute the noise levels and ADC steps from the settings."""
        s = self.settings
        n = self._n
        lmax = float(2 ** int(s.length_adc_bits) - 1)
        pmax = float(2 ** int(s.pressure_adc_bits) - 1)
        self._q[:n] = self.stroke / lmax
        self._q[n:] = s.pressure_full_scale_pa / pmax
        np.divide(1.0, self._q, out=self._inv_q)
        self._top[:n] = lmax
        self._top[n:] = pmax
        self._sd[:n] = s.length_noise_sd_m
        self._sd[n:] = s.pressure_noise_sd_pa

    @property
    def length_step_m(self) -> np.ndarray:
        return self._q[:self._n].copy()

    @property
    def pressure_step_pa(self) -> float:
        return float(self._q[self._n])

    def sample(self, length: np.ndarray, p: np.ndarray, out_length: np.ndarray,
               out_pa: np.ndarray, out_pb: np.ndarray) -> None:
        """Write measured lengths (10,) and pressures (2 x 10 -> a, b) into the ``out`` arrays."""
        n = self._n
        x = self._x
        np.subtract(length, self.min_length, out=x[:n])
        x[n:] = p.reshape(-1)
        noise = self.rng.standard_normal(out=self._noise)
        noise *= self._sd
        x += noise
        x *= self._inv_q
        np.rint(x, out=x)
        np.maximum(x, 0.0, out=x)
        np.minimum(x, self._top, out=x)
        x *= self._q
        np.add(x[:n], self.min_length, out=out_length)
        out_pa[:] = x[n:2 * n]
        out_pb[:] = x[2 * n:]


class FootswitchSensor:
    """Heel switches following the walker's loading, with occasional glitches.

    Args:
        rng: the plant's random generator.
        rate_hz: mean glitch rate (0 disables glitches).
    """

    def __init__(self, rng: np.random.Generator, rate_hz: float) -> None:
        self.rng = rng
        self.rate_hz = 0.0
        self._next = math.inf
        self._toggle_until = [-1.0, -1.0]   # left, right
        self._miss_armed = [False, False]
        self._missing = [False, False]
        self._prev = [False, False]
        self.glitches = 0
        self.set_rate(rate_hz, 0.0)

    def set_rate(self, rate_hz: float, now: float) -> None:
        """Change the glitch rate; the next glitch is drawn from ``now``."""
        if not (math.isfinite(rate_hz) and rate_hz >= 0.0):
            raise ValueError(f'footswitch glitch rate must be >= 0, got {rate_hz}')
        self.rate_hz = float(rate_hz)
        self._next = now + self.rng.exponential(1.0 / rate_hz) if rate_hz > 0 else math.inf

    def _glitch(self, now: float) -> None:
        self.glitches += 1
        foot = int(self.rng.integers(2))
        if self.rng.random() < 0.5:
            self._toggle_until[foot] = now + self.rng.uniform(_TOGGLE_MIN_S, _TOGGLE_MAX_S)
        else:
            self._miss_armed[foot] = True
        self._next = now + self.rng.exponential(1.0 / self.rate_hz)

    def sample(self, now: float, left: bool, right: bool) -> tuple[bool, bool]:
        """Measured (left, right) switch states at time ``now`` for the true loading."""
        if now >= self._next:
            self._glitch(now)
        out = [left, right]
        for i, loaded in enumerate((left, right)):
            if loaded and not self._prev[i] and self._miss_armed[i]:
                self._miss_armed[i] = False
                self._missing[i] = True          # this strike is missed: open for the stance
            if not loaded:
                self._missing[i] = False
            self._prev[i] = loaded
            v = loaded and not self._missing[i]
            if now < self._toggle_until[i]:
                v = not v
            out[i] = v
        return out[0], out[1]
