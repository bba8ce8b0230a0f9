"""Pneumatic cylinder model: compressible-air chambers, proportional servovalves, relief valves.

Shared by the plant (which integrates it) and the controller (whose nonlinear force tracking
inverts it), so that a deliberate model error is a config change in one place, not a drift.

Per chamber (adiabatic, ideal gas; Bobrow & McDonell 1998):

    dP/dt = (gamma R T / V) mdot - gamma (P / V) dV/dt

Mass flow through an orifice of area A from p_up to p_down (ISO 6358 form):

    choked   (p_down/p_up <= b):  mdot = Cd A p_up sqrt(gamma/(R T)) (2/(gamma+1))^((gamma+1)/(2(gamma-1)))
    unchoked (p_down/p_up >  b):  mdot = Cd A p_up sqrt(2 gamma/(R T (gamma-1)) (r^(2/gamma) - r^((gamma+1)/gamma)))

with the critical ratio b = (2/(gamma+1))^(gamma/(gamma-1)) (0.528 for air). A servovalve spool
command u in [-1, 1] opens the chamber to supply (u > 0) or to atmosphere (u < 0) with area
|u| A_valve. Net piston force (positive extends): F = p_a A_a - p_b A_b - p_atm (A_a - A_b).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pam_pogo_core.geometry import Geometry


@dataclass(frozen=True)
class PneumaticParams:
    """Air and valve constants (from ``geometry.yaml``, section ``pneumatics``)."""

    supply_pa: float            # absolute
    atmosphere_pa: float
    temperature_k: float
    gamma: float
    gas_constant: float
    discharge_coefficient: float
    valve_area_m2: float
    vent_area_m2: float
    valve_time_constant_s: float

    @classmethod
    def from_geometry(cls, geom: Geometry) -> 'PneumaticParams':
        p = geom.pneumatics
        return cls(supply_pa=geom.supply_pressure_pa, atmosphere_pa=geom.atmosphere_pa,
                   temperature_k=p['temperature_k'], gamma=p['gamma'],
                   gas_constant=p['gas_constant_j_per_kg_k'],
                   discharge_coefficient=p['discharge_coefficient'],
                   valve_area_m2=p['valve_orifice_area_m2'],
                   vent_area_m2=p['vent_orifice_area_m2'],
                   valve_time_constant_s=p['valve_time_constant_s'])

    @property
    def critical_ratio(self) -> float:
        g = self.gamma
        return (2.0 / (g + 1.0)) ** (g / (g - 1.0))

    @property
    def rt(self) -> float:
        return self.gas_constant * self.temperature_k


def mass_flow(p_up: np.ndarray, p_down: np.ndarray, area: np.ndarray | float,
              params: PneumaticParams) -> np.ndarray:
    """Mass flow [kg/s] through orifices of ``area`` from ``p_up`` to ``p_down`` (>= 0).

    Where ``p_down > p_up`` the flow is zero (use :func:`signed_flow` for either direction).
    """
    g = params.gamma
    p_up = np.asarray(p_up, dtype=float)
    ratio = np.clip(np.asarray(p_down, dtype=float) / np.maximum(p_up, 1.0), 0.0, 1.0)
    base = params.discharge_coefficient * np.asarray(area, dtype=float) * p_up
    choked = np.sqrt(g / params.rt) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
    sub = np.sqrt(np.maximum(2.0 * g / (params.rt * (g - 1.0))
                             * (ratio ** (2.0 / g) - ratio ** ((g + 1.0) / g)), 0.0))
    return base * np.where(ratio <= params.critical_ratio, choked, sub)


def signed_flow(p_from: np.ndarray, p_to: np.ndarray, area: np.ndarray | float,
                params: PneumaticParams) -> np.ndarray:
    """Mass flow [kg/s] from ``p_from`` to ``p_to``; negative when it runs the other way."""
    fwd = mass_flow(p_from, p_to, area, params)
    back = mass_flow(p_to, p_from, area, params)
    return np.where(np.asarray(p_from) >= np.asarray(p_to), fwd, -back)


def valve_flow_in(spool: np.ndarray, p_chamber: np.ndarray, params: PneumaticParams) -> np.ndarray:
    """Net mass flow [kg/s] into a chamber through its servovalve at spool position ``spool``."""
    spool = np.asarray(spool, dtype=float)
    area = np.abs(spool) * params.valve_area_m2
    fill = mass_flow(params.supply_pa, p_chamber, area, params)
    dump = mass_flow(p_chamber, params.atmosphere_pa, area, params)
    return np.where(spool >= 0.0, fill, -dump)


def max_flow_in(p_chamber: np.ndarray, params: PneumaticParams) -> tuple[np.ndarray, np.ndarray]:
    """Largest mass flow in (spool +1) and out (spool -1, as a negative number) of a chamber."""
    fill = mass_flow(params.supply_pa, p_chamber, params.valve_area_m2, params)
    dump = -mass_flow(p_chamber, params.atmosphere_pa, params.valve_area_m2, params)
    return fill, dump


def net_force(p_a: np.ndarray, p_b: np.ndarray, area_a: np.ndarray, area_b: np.ndarray,
              atmosphere_pa: float) -> np.ndarray:
    """Net piston force [N] from absolute chamber pressures (positive extends)."""
    return p_a * area_a - p_b * area_b - atmosphere_pa * (area_a - area_b)


#: Velocity scale v0 of the smoothed Coulomb seal friction F_c tanh(v / v0) of the plant [m/s].
SEAL_FRICTION_SMOOTHING_MPS = 0.005


def seal_friction(velocity: np.ndarray, coulomb_n: np.ndarray, viscous_n_s_per_m: np.ndarray,
                  smoothing_mps: float = SEAL_FRICTION_SMOOTHING_MPS, *,
                  out: np.ndarray | None = None, tmp: np.ndarray | None = None) -> np.ndarray:
    """Seal friction [N] opposing the rod: ``F_c tanh(v / v0) + b v`` (positive for v > 0).

    The force on the load is the pneumatic force minus this (geometry.yaml's seal model). The
    plant applies it with v0 = :data:`SEAL_FRICTION_SMOOTHING_MPS`; the controller's friction
    compensation and the analysis's belt force use the same function. ``out`` and ``tmp``
    (arrays shaped like ``velocity``) make it allocation-free for the 500 Hz loops.
    """
    v = np.asarray(velocity, dtype=float)
    out = np.empty_like(v) if out is None else out
    tmp = np.empty_like(v) if tmp is None else tmp
    np.divide(v, smoothing_mps, out=out)
    np.tanh(out, out=out)
    out *= coulomb_n
    np.multiply(viscous_n_s_per_m, v, out=tmp)
    out += tmp
    return out


class CylinderBank:
    """Chamber pressures of N cylinders, integrated at the plant step (vectorized, no loops).

    Both chambers of every cylinder are held in one (2, N) array (row 0 cap side, row 1 rod
    side) so a step is a handful of numpy operations on preallocated buffers. Each chamber is
    connected, through the open area of its servovalve (and of its relief valve when vented),
    to one reservoir: the supply when its spool is positive, the atmosphere otherwise. Flow runs
    either way through that orifice (ISO 6358 form above, with up/down swapped when the chamber
    is above the reservoir), so a vented chamber that a moving piston expands draws air back in
    and stays at atmosphere instead of going sub-atmospheric. Explicit integration of the chamber
    law with a monotone limiter: within one step a chamber cannot be carried past the pressure
    of the reservoir it is connected to, which keeps the large relief-valve flow stable at a
    2 ms step.
    """

    def __init__(self, geom: Geometry, params: PneumaticParams | None = None, *,
                 initial_pressure_pa: float | None = None) -> None:
        self.params = prm = params or PneumaticParams.from_geometry(geom)
        self.area = np.vstack([geom.area_a_m2, geom.area_b_m2])          # (2, N)
        self.min_length = geom.min_length_m
        self.stroke = geom.max_length_m - geom.min_length_m
        self.dead = geom.dead_volume_m3
        p0 = prm.atmosphere_pa if initial_pressure_pa is None else initial_pressure_pa
        n = geom.area_a_m2.size
        self.p = np.full((2, n), float(p0))
        self.spool = np.zeros((2, n))
        self._k = prm.gamma * prm.rt
        self._sign = np.array([[1.0], [-1.0]])        # chamber volume change per extension
        self._rod_area = self.area[0] - self.area[1]
        # phi(r) = |mdot| / (A p_up) tabulated against s = sqrt(1 - r), in which it is smooth.
        self._phi_s = np.linspace(0.0, 1.0, 1025)
        r_tab = 1.0 - self._phi_s ** 2
        self._phi_tab = mass_flow(1.0, r_tab, 1.0, prm)
        # Volumes: V = vol0 + signed_area * x (x = piston travel from the retracted end).
        self._signed_area = self._sign * self.area
        self._vol0 = np.vstack([self.dead, self.dead + self.area[1] * self.stroke])
        # Preallocated work arrays (2, N).
        self._cmd = np.zeros((2, n))
        self._buf = [np.zeros((2, n)) for _ in range(6)]
        self._mask = np.zeros((2, n), dtype=bool)
        self._mask2 = np.zeros((2, n), dtype=bool)
        self._lag_dt = -1.0
        self._lag = 0.0

    @property
    def p_a(self) -> np.ndarray:
        return self.p[0]

    @property
    def p_b(self) -> np.ndarray:
        return self.p[1]

    def volumes(self, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Chamber volumes [m^3] at cylinder ``length`` (piston position clipped to the stroke)."""
        x = np.clip(length - self.min_length, 0.0, self.stroke)
        return self.dead + self.area[0] * x, self.dead + self.area[1] * (self.stroke - x)

    def force(self) -> np.ndarray:
        """Net piston forces [N] (positive extends)."""
        return (self.p[0] * self.area[0] - self.p[1] * self.area[1]
                - self.params.atmosphere_pa * self._rod_area)

    def vent_now(self) -> None:
        """Relief valves fully open for a long time: every chamber at atmosphere."""
        self.p[:] = self.params.atmosphere_pa
        self.spool[:] = 0.0

    def step(self, length: np.ndarray, velocity: np.ndarray, valve_a: np.ndarray,
             valve_b: np.ndarray, vented: bool, dt: float) -> None:
        """Advance the chamber pressures by ``dt`` under the given valve commands.

        Args:
            length: cylinder lengths [m].
            velocity: cylinder extension rates [m/s].
            valve_a, valve_b: commanded spool positions in [-1, 1] (clipped; non-finite values
                are treated as closed).
            vented: relief valves open; servovalve commands are ignored then and the supply is
                shut off, so every chamber only dumps to (or draws from) atmosphere.
            dt: step [s].
        """
        prm = self.params
        p = self.p
        spool = self.spool
        cmd = self._cmd
        res, area, flow, work, vol, comp = self._buf
        mask = self._mask
        if dt != self._lag_dt:
            self._lag_dt = dt
            self._lag = float(np.exp(-dt / prm.valve_time_constant_s))
        # Spool: first-order lag toward the command (zero when vented).
        if vented:
            cmd.fill(0.0)
        else:
            cmd[0] = valve_a
            cmd[1] = valve_b
            if not np.isfinite(cmd).all():
                np.nan_to_num(cmd, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            np.minimum(cmd, 1.0, out=cmd)
            np.maximum(cmd, -1.0, out=cmd)
        spool -= cmd
        spool *= self._lag
        spool += cmd
        # Reservoir and open orifice area of every chamber.
        res.fill(prm.atmosphere_pa)
        if vented:
            np.minimum(spool, 0.0, out=area)
            area *= -prm.valve_area_m2         # exhausting spools add to the relief path
            area += prm.vent_area_m2
        else:
            np.greater(spool, 0.0, out=mask)
            res[mask] = prm.supply_pa
            np.abs(spool, out=area)
            area *= prm.valve_area_m2
        # Bidirectional orifice flow |mdot| = A p_up phi(r), r = p_down / p_up (ISO 6358).
        np.maximum(p, res, out=flow)            # p_up
        np.minimum(p, res, out=work)
        work /= flow                            # r in (0, 1]
        np.subtract(1.0, work, out=work)
        np.sqrt(work, out=work)                 # phi is smooth (nearly linear) in sqrt(1 - r)
        flow *= np.interp(work, self._phi_s, self._phi_tab)
        flow *= area
        # Chamber volumes and the compression term -gamma (P / V) dV/dt dt.
        w0 = work[0]
        np.subtract(length, self.min_length, out=w0)
        np.maximum(w0, 0.0, out=w0)
        np.minimum(w0, self.stroke, out=w0)
        work[1] = w0
        np.multiply(work, self._signed_area, out=vol)
        vol += self._vol0
        np.multiply(self._signed_area, velocity, out=comp)
        comp *= p
        comp *= -prm.gamma * dt
        comp /= vol
        # Flow term (gamma R T / V) |mdot| dt, limited to |p - reservoir|: within a step the
        # flow cannot carry a chamber past the reservoir it is connected to (monotone limiter).
        flow *= self._k * dt
        flow /= vol
        np.subtract(res, p, out=work)           # signed distance to the reservoir
        np.abs(work, out=area)
        np.minimum(flow, area, out=flow)
        np.copysign(flow, work, out=flow)       # flow runs toward the reservoir
        p += flow
        p += comp
        np.maximum(p, 0.05 * prm.atmosphere_pa, out=p)
