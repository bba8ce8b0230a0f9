"""Hierarchical force/position control of PAM and POGO (paper sections II.B and II.C).

Outer loop, task space (section II.C): the PD law of eq. (1) with the diagonal gains of Table I,
with the sign that restores toward the reference (the printed eq. (1) lacks the minus sign),

    tau_d = -G_P (x - x_d) - G_D (xdot - xdot_d) + w e_z,

plus a constant upward force ``w`` on z that partially carries the device's weight (40-80 N).
In backdrive the PD term is absent: only ``w e_z`` is commanded, the device yields.

Engagement (bumpless transfer): when a joint group (PAM's five axes, POGO's four) comes under
position control, from backdrive or from safe, its PD term is faded in over ``engage_ramp_s``
with a smoothstep ``3 s^2 - 2 s^3`` of the time since: at the first engaged step the group's
force is the backdrive's (zero PD force, whatever the distance to the reference and the body's
speed), and the force and its rate are continuous at both ends of the ramp. Without it a
reference that starts away from the body (an amplitude scale, a knee offset, a walker out of
step) or a moving body (``-G_D xdot``) steps the force at the switch (measured in
docs/ARCHITECTURE.md, "Modes"). 0 disables the fade.

Force distribution: ``tau_d`` is a generalized force on the nine task axes; the cylinders
produce ``tau = J^T f`` (virtual work, ``J = d length / d position``). POGO is block diagonal
(hip torque / (d length / d angle), knee force directly). PAM has six cylinders for five DOF, so
``J^T f = tau`` has a one-dimensional family of solutions ``f + c n`` with ``J^T n = 0``: ``n``
is the internal force with which the cylinders would fight each other (squeezing the belt
between the tripods) without moving it. The minimum-norm solution ``f = J (J^T J)^-1 tau`` lies in
the range of ``J``, orthogonal to ``n``: it uses all six cylinders, sharing the load, with no
internal force at all. Forces beyond what the supply pressure can produce are scaled down
together (PAM: the direction of the task force is kept) or clipped (POGO), and reported.

Inner loop, per cylinder (section II.B, [21], [22]): nonlinear force tracking. Each chamber
follows the adiabatic chamber law of :mod:`pam_pogo_core.pneumatics`,

    dP/dt = (gamma R T / V) mdot -/+ gamma (P / V) A v,

so the net force ``F = P_a A_a - P_b A_b - p_atm (A_a - A_b)`` obeys
``dF/dt = A_a dP_a/dt - A_b dP_b/dt``. The tracker asks for ``dF/dt = Fdot_d + k_f (F_d - F)``
(first-order error dynamics) and, with the second valve, for ``d(P_a + P_b)/dt =
k_s (S_d - (P_a + P_b))``, which holds the pressure sum at a configured level instead of letting
both chambers build up toward the supply (more seal friction, less compliance: the reason the
paper uses two valves). The two rate targets give each chamber's pressure rate; the volume term
is cancelled with the measured velocity; the mass flows are inverted through the valve model
(:func:`pneumatics.max_flow_in`) into spool commands in [-1, 1]. When a valve saturates the
force target has priority: the pressure-sum target is met only as far as the force allows.
Every parameter is the plant's (``geometry.yaml``), optionally scaled by model-error factors.

Seal friction: the pneumatic force tracked is the chamber force; the piston seals subtract their
Coulomb and viscous friction from it before it reaches the belt. With ``friction_compensation``
c in [0, 1] the desired pneumatic force gets ``c (F_c tanh(v / v_0) + b v)`` added (the seal
model of ``geometry.yaml``, ``v`` the measured cylinder rate), so that in backdrive the net force
on the person is ``(1 - c)`` of the seal friction instead of all of it: with c < 1 the device
still dissipates (its true work stays negative), but a weak walker is no longer held back.
c = 0 is the paper's literal backdrive (desired pneumatic force zero); the price of c > 0 is
that the work computed from the measured pressures alone (the paper's Fig. 8 estimate, which
cannot see seal friction) turns positive in backdrive.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg.lapack import dgels

from pam_pogo_core.blend import smoothstep
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import (HIP_CYLINDERS, KNEE_CYLINDERS, N_CYL, N_PAM, N_PAM_CYL,
                                    N_TASK, Geometry)
from pam_pogo_core.modes import (CONTROLLER_MODES, MODE_BACKDRIVE, MODE_POSITION, MODE_SAFE,
                                 REASON_REFERENCE_NOT_FINITE)
from pam_pogo_core.pneumatics import PneumaticParams, mass_flow, seal_friction
from pam_pogo_core.timing import SAMPLE_PERIOD_S

#: Table I proportional gains in task-axis order (x forward, y lateral, z up, rotation,
#: obliquity, left hip, left knee, right hip, right knee) [N/m or N m/rad].
TABLE_I_GAINS_P = (3000.0, 2800.0, 3000.0, 200.0, 200.0, 80.0, 350.0, 80.0, 350.0)
#: Table I derivative gains, same order [N s/m or N m s/rad].
TABLE_I_GAINS_D = (150.0, 150.0, 150.0, 20.0, 20.0, 5.0, 30.0, 5.0, 30.0)

MODES = CONTROLLER_MODES
_REASON_POSITION = {(True, True): 'position: PAM+POGO', (True, False): 'position: PAM',
                    (False, True): 'position: POGO'}
_Z = 2
_HIP = list(HIP_CYLINDERS)
_KNEE = list(KNEE_CYLINDERS)
_POGO_CYL = slice(N_PAM_CYL, N_CYL)
_POGO_AXES = slice(N_PAM, N_TASK)
_HIP_AXES = [5, 7]
_KNEE_AXES = [6, 8]


def task_pd(position: np.ndarray, velocity: np.ndarray, position_d: np.ndarray,
            velocity_d: np.ndarray, gains_p: np.ndarray, gains_d: np.ndarray,
            out: np.ndarray | None = None) -> np.ndarray:
    """Task-space PD of eq. (1) with the restoring sign: ``-G_P (x - x_d) - G_D (xdot - xdot_d)``.

    The gain matrices are diagonal (Table I), passed as vectors. Angles are not wrapped: the
    hard stops keep every angular axis within +-40 deg.
    """
    out = np.empty_like(position) if out is None else out
    np.subtract(position_d, position, out=out)
    out *= gains_p
    out += gains_d * (velocity_d - velocity)
    return out


def cylinder_force_limits(geom: Geometry, *, supply_pa: float | None = None,
                          fraction: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Most negative and most positive net force (10,) each cylinder can produce [N].

    Extending: cap side at supply, rod side at atmosphere, ``(p_s - p_atm) A_a``; retracting:
    ``-(p_s - p_atm) A_b``. ``fraction`` < 1 keeps a margin (the last bit of pressure takes
    ever longer to reach).
    """
    p_s = geom.supply_pressure_pa if supply_pa is None else float(supply_pa)
    gauge = p_s - geom.atmosphere_pa
    return -fraction * gauge * geom.area_b_m2, fraction * gauge * geom.area_a_m2


class ForceDistributor:
    """Task force (9,) -> cylinder forces (10,) through the length Jacobian (see module doc).

    Args:
        geom: device geometry (areas and supply pressure give the force limits).
        force_limit_fraction: fraction of the theoretical force range that is commanded.
    """

    def __init__(self, geom: Geometry, *, force_limit_fraction: float = 0.9) -> None:
        if not 0 < force_limit_fraction <= 1:
            raise ConfigError('force_limit_fraction must be in (0, 1]')
        self.lower_n, self.upper_n = cylinder_force_limits(geom, fraction=force_limit_fraction)
        self.force_n = np.zeros(N_CYL)
        self.saturated = np.zeros(N_CYL, dtype=bool)
        self._rhs = np.zeros(N_PAM_CYL)

    def distribute(self, length_jacobian: np.ndarray, task_force: np.ndarray) -> np.ndarray:
        """Cylinder forces realizing ``task_force`` (``J^T f = tau`` within the force limits).

        PAM: minimum-norm ``f = J (J^T J)^-1 tau`` (no component along the internal-force
        direction ``n``, ``J^T n = 0``), solved by LAPACK dgels on the underdetermined system
        ``J^T f = tau``; if a cylinder exceeds its limit the six forces are scaled down together.
        POGO: hip force = hip torque / (d length / d angle), knee force = knee axis force.

        Returns:
            ``self.force_n`` (overwritten by the next call); ``self.saturated`` flags the
            cylinders whose demand exceeded the limit.
        """
        f = self.force_n
        sat = self.saturated
        jac_pam = length_jacobian[:N_PAM_CYL, :N_PAM]
        rhs = self._rhs
        rhs[:N_PAM] = task_force[:N_PAM]
        rhs[N_PAM:] = 0.0
        _, x, info = dgels(jac_pam.T, rhs)
        if info != 0 or not np.all(np.isfinite(x)):
            # Singular pose (not in the workspace): command nothing rather than something huge.
            f[:N_PAM_CYL] = 0.0
        else:
            f[:N_PAM_CYL] = x
        # Uniform scaling keeps the task-force direction (clipping one cylinder would not).
        lo, hi = self.lower_n, self.upper_n
        over_hi = f[:N_PAM_CYL] > hi[:N_PAM_CYL]
        over_lo = f[:N_PAM_CYL] < lo[:N_PAM_CYL]
        sat[:N_PAM_CYL] = over_hi | over_lo
        if sat[:N_PAM_CYL].any():
            with np.errstate(divide='ignore', invalid='ignore'):
                ratio = np.where(f[:N_PAM_CYL] > 0, hi[:N_PAM_CYL] / f[:N_PAM_CYL],
                                 lo[:N_PAM_CYL] / f[:N_PAM_CYL])
            f[:N_PAM_CYL] *= float(np.min(ratio[sat[:N_PAM_CYL]]))
        dl_dq = length_jacobian[_HIP, _HIP_AXES]
        # The kinematics rejects hip lengths beyond the linkage's reach, so |dl/dq| is bounded
        # away from zero there; guard anyway so a bad Jacobian cannot command infinity.
        safe = np.abs(dl_dq) > 1e-6
        f[_HIP] = np.where(safe, task_force[_HIP_AXES] / np.where(safe, dl_dq, 1.0), 0.0)
        f[_KNEE] = task_force[_KNEE_AXES]
        pogo = f[_POGO_CYL]
        sat[_POGO_CYL] = (pogo > hi[_POGO_CYL]) | (pogo < lo[_POGO_CYL])
        np.clip(pogo, lo[_POGO_CYL], hi[_POGO_CYL], out=pogo)
        return f


class ForceTracker:
    """Nonlinear force tracking of every cylinder with two valves each (see module doc).

    Args:
        geom: device geometry and pneumatics (the plant's ``geometry.yaml``).
        period_s: control period [s] (the valve-lag compensation needs it).
        force_gain: ``k_f`` of the force error dynamics [1/s].
        pressure_sum_gain: ``k_s`` of the pressure-sum regulation [1/s].
        mean_pressure_pa: regulated mean chamber pressure (absolute) [Pa]; the sum target is
            ``2 * mean_pressure_pa``, raised/lowered only as far as a desired force needs.
        pressure_margin_pa: chamber pressures the sum target keeps away from atmosphere and
            supply [Pa].
        valve_lag_compensation: invert the valve's first-order spool lag (the plant's model)
            so the spool reached at the end of the step is the desired one.
        valve_area_scale, piston_area_scale, dead_volume_scale: deliberate model errors (the
            controller's model of the hardware = plant's value times this factor) [1].
    """

    def __init__(self, geom: Geometry, *, period_s: float = SAMPLE_PERIOD_S, force_gain: float = 150.0,
                 pressure_sum_gain: float = 20.0, mean_pressure_pa: float = 1.6e5,
                 pressure_margin_pa: float = 1.0e4, valve_lag_compensation: bool = True,
                 valve_area_scale: float = 1.0, piston_area_scale: float = 1.0,
                 dead_volume_scale: float = 1.0) -> None:
        for name, value in (('period_s', period_s), ('valve_area_scale', valve_area_scale),
                            ('piston_area_scale', piston_area_scale),
                            ('dead_volume_scale', dead_volume_scale)):
            if not value > 0:
                raise ConfigError(f'force tracker: {name} must be positive, got {value}')
        if force_gain < 0 or pressure_sum_gain < 0 or pressure_margin_pa < 0:
            raise ConfigError('force tracker: gains and pressure margin must be non-negative')
        base = PneumaticParams.from_geometry(geom)
        if not base.atmosphere_pa < mean_pressure_pa < base.supply_pa:
            raise ConfigError(f'force tracker: mean_pressure_pa={mean_pressure_pa} must lie '
                              f'between atmosphere ({base.atmosphere_pa}) and supply '
                              f'({base.supply_pa}) Pa')
        self.params = dataclasses.replace(base, valve_area_m2=base.valve_area_m2
                                          * valve_area_scale)
        self.period_s = float(period_s)
        self.force_gain = float(force_gain)
        self.pressure_sum_gain = float(pressure_sum_gain)
        self.mean_pressure_pa = float(mean_pressure_pa)
        self.pressure_margin_pa = float(pressure_margin_pa)
        self.valve_lag_compensation = bool(valve_lag_compensation)
        self.area_a = geom.area_a_m2 * piston_area_scale
        self.area_b = geom.area_b_m2 * piston_area_scale
        self.dead = geom.dead_volume_m3 * dead_volume_scale
        self.min_length = geom.min_length_m
        self.stroke = geom.max_length_m - geom.min_length_m
        prm = self.params
        self._k = prm.gamma * prm.rt
        self._lag = float(np.exp(-period_s / prm.valve_time_constant_s))
        self._sum_area = self.area_a + self.area_b
        self._rod_area = self.area_a - self.area_b
        #: Spool positions the valves are believed to have reached (row 0 cap, row 1 rod side).
        self.spool = np.zeros((2, N_CYL))
        self.valve_a = np.zeros(N_CYL)
        self.valve_b = np.zeros(N_CYL)
        self.force_n = np.zeros(N_CYL)
        self._up = np.zeros((4, N_CYL))
        self._down = np.full((4, N_CYL), self.params.atmosphere_pa)

    def reset(self) -> None:
        """Valves closed and at rest (after a vent or a restart)."""
        self.spool[:] = 0.0
        self.valve_a[:] = 0.0
        self.valve_b[:] = 0.0

    def close_valves(self) -> tuple[np.ndarray, np.ndarray]:
        """Command every valve closed (safe mode); the spool model decays accordingly."""
        self.valve_a[:] = 0.0
        self.valve_b[:] = 0.0
        self.spool *= self._lag
        return self.valve_a, self.valve_b

    def net_force(self, p_a: np.ndarray, p_b: np.ndarray) -> np.ndarray:
        """Net piston force [N] in the controller's model (positive extends)."""
        return p_a * self.area_a - p_b * self.area_b - self.params.atmosphere_pa * self._rod_area

    def pressure_sum_target(self, force_d: np.ndarray) -> np.ndarray:
        """Target ``P_a + P_b`` [Pa]: the configured level, moved only as far as ``force_d``
        needs to keep both chambers ``pressure_margin_pa`` inside [atmosphere, supply]."""
        prm = self.params
        fp = force_d + prm.atmosphere_pa * self._rod_area     # = P_a A_a - P_b A_b
        low = prm.atmosphere_pa + self.pressure_margin_pa
        high = prm.supply_pa - self.pressure_margin_pa
        s_min = np.maximum((low * self._sum_area - fp) / self.area_b,
                           (low * self._sum_area + fp) / self.area_a)
        s_max = np.minimum((high * self._sum_area - fp) / self.area_b,
                           (high * self._sum_area + fp) / self.area_a)
        return np.minimum(np.maximum(2.0 * self.mean_pressure_pa, s_min), s_max)

    def command(self, force_d: np.ndarray, force_rate_d: np.ndarray, p_a: np.ndarray,
                p_b: np.ndarray, length: np.ndarray, velocity: np.ndarray,
                supply_pa: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Spool commands (cap side, rod side) in [-1, 1] that track ``force_d``.

        Args:
            force_d: desired net forces [N]; force_rate_d: their time derivative [N/s].
            p_a, p_b: measured absolute chamber pressures [Pa].
            length, velocity: cylinder lengths [m] and extension rates [m/s].
            supply_pa: measured supply pressure [Pa]; the configured one when None or
                implausible.

        Returns:
            ``(self.valve_a, self.valve_b)``, overwritten by the next call. ``self.force_n``
            holds the force of the measured pressures in the controller's model.
        """
        prm = self.params
        if supply_pa is None or not prm.atmosphere_pa < supply_pa < 2.0 * prm.supply_pa:
            supply_pa = prm.supply_pa
        area_a, area_b = self.area_a, self.area_b
        x = np.clip(length - self.min_length, 0.0, self.stroke)
        vol_a = self.dead + area_a * x
        vol_b = self.dead + area_b * (self.stroke - x)
        force = self.net_force(p_a, p_b)
        self.force_n[:] = force
        rate_f = force_rate_d + self.force_gain * (force_d - force)
        rate_s = self.pressure_sum_gain * (self.pressure_sum_target(force_d) - (p_a + p_b))
        # Largest fill (> 0) and dump (< 0) mass flows of both chambers, in one call:
        # rows: supply -> a, supply -> b, a -> atmosphere, b -> atmosphere.
        up, down = self._up, self._down
        up[:2] = supply_pa
        up[2] = p_a
        up[3] = p_b
        down[0] = p_a
        down[1] = p_b
        flows = mass_flow(up, down, prm.valve_area_m2, prm)
        fill = flows[:2]
        dump = -flows[2:]
        g = prm.gamma
        k = self._k
        comp_a = g * p_a * area_a * velocity          # volume-change terms of the chamber law
        comp_b = -g * p_b * area_b * velocity
        a_hi = (k * fill[0] - comp_a) / vol_a         # reachable pressure rates [Pa/s]
        a_lo = (k * dump[0] - comp_a) / vol_a
        b_hi = (k * fill[1] - comp_b) / vol_b
        b_lo = (k * dump[1] - comp_b) / vol_b
        # On the line A_a rate_a - A_b rate_b = rate_f, rate_a is limited by both boxes.
        t_lo = np.maximum(a_lo, (area_b * b_lo + rate_f) / area_a)
        t_hi = np.minimum(a_hi, (area_b * b_hi + rate_f) / area_a)
        t_star = (rate_f + area_b * rate_s) / self._sum_area
        feasible = t_lo <= t_hi
        rate_a = np.clip(t_star, t_lo, np.maximum(t_lo, t_hi))
        rate_b = (area_a * rate_a - rate_f) / area_b
        # Force rate out of reach: the corner of the box that comes closest to it.
        up = rate_f > area_a * a_hi - area_b * b_lo
        rate_a = np.where(feasible, rate_a, np.where(up, a_hi, a_lo))
        rate_b = np.where(feasible, rate_b, np.where(up, b_lo, b_hi))
        mdot_a = (vol_a * rate_a + comp_a) / k
        mdot_b = (vol_b * rate_b + comp_b) / k
        # Flow is proportional to the open area, so the spool is the fraction of the full flow.
        tiny = 1e-12
        spool = np.empty((2, N_CYL))
        spool[0] = np.where(mdot_a >= 0.0, mdot_a / np.maximum(fill[0], tiny),
                            mdot_a / np.maximum(-dump[0], tiny))
        spool[1] = np.where(mdot_b >= 0.0, mdot_b / np.maximum(fill[1], tiny),
                            mdot_b / np.maximum(-dump[1], tiny))
        np.clip(spool, -1.0, 1.0, out=spool)
        if self.valve_lag_compensation:
            # Spool lag s' = c + (s - c) e: command c so that s' is the wanted spool.
            cmd = (spool - self.spool * self._lag) / (1.0 - self._lag)
            np.clip(cmd, -1.0, 1.0, out=cmd)
        else:
            cmd = spool
        self.spool *= self._lag
        self.spool += (1.0 - self._lag) * cmd
        self.valve_a[:] = cmd[0]
        self.valve_b[:] = cmd[1]
        return self.valve_a, self.valve_b


class RateFilter:
    """Filtered time derivative of a vector signal (first-order low-pass, bilinear)."""

    def __init__(self, n: int, period_s: float, cutoff_hz: float) -> None:
        if not 0 < cutoff_hz < 0.5 / period_s:
            raise ConfigError(f'cutoff_hz must be in (0, {0.5 / period_s}) Hz, got {cutoff_hz}')
        k = np.tan(np.pi * cutoff_hz * period_s)
        self.b = k / (1.0 + k)
        self.a = (k - 1.0) / (k + 1.0)
        self.period_s = period_s
        self._prev = np.zeros(n)
        self._raw_prev = np.zeros(n)
        self.output = np.zeros(n)
        self.initialized = False

    def reset(self) -> None:
        self.initialized = False
        self.output[:] = 0.0
        self._raw_prev[:] = 0.0

    def update(self, x: np.ndarray, gap_steps: int = 1) -> np.ndarray:
        if not self.initialized:
            self._prev[:] = x
            self.initialized = True
            return self.output
        raw = (x - self._prev) / (gap_steps * self.period_s)
        self._prev[:] = x
        y = self.output
        # y_k = b (u_k + u_{k-1}) - a y_{k-1}
        y *= -self.a
        y += self.b * (raw + self._raw_prev)
        self._raw_prev[:] = raw
        return y


@dataclass
class Reference:
    """Desired task state for one step (a ReferenceState without ROS)."""

    step: int
    pam_active: bool
    pogo_active: bool
    position: np.ndarray
    velocity: np.ndarray
    #: Multipliers (9,) of the P and D gains for this step (gain schedule x assistance level,
    #: pam_pogo_core.assist); None: the configured gains.
    gain_scale_p: np.ndarray | None = None
    gain_scale_d: np.ndarray | None = None


@dataclass
class ControlOutput:
    """What the controller decided for one step (arrays reused between steps)."""

    step: int = 0
    mode: str = MODE_SAFE
    reason: str = 'safety not armed'
    reference_used: bool = False
    reference_step: int = 0
    valve_a: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    valve_b: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    task_force_desired: np.ndarray = field(default_factory=lambda: np.zeros(N_TASK))
    force_desired_n: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    force_measured_n: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    force_error_n: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL))
    force_saturated: np.ndarray = field(default_factory=lambda: np.zeros(N_CYL, dtype=bool))


def _vector(name: str, value: object, *, non_negative: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (N_TASK,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f'{name}: need {N_TASK} finite values, got {value!r}')
    if non_negative and np.any(arr < 0):
        raise ConfigError(f'{name}: values must be non-negative, got {value!r}')
    return arr


class Controller:
    """One control step: mode -> task force -> cylinder forces -> valve commands.

    Modes (per step):

    * ``safe``: valves closed (0.0) when the device is not armed (safety VENTED or never
      heard), the relief valves are open, or the kinematic state is invalid.
    * ``position`` on the PAM axes when the step's reference has ``pam_active``, on the POGO
      axes when it has ``pogo_active``; ``backdrive`` (zero task force) on the other group.
      Without a reference there is no position control at all.
    * The weight compensation ``w`` acts upward on z in both backdrive and position, and the
      seal-friction compensation (``friction_compensation``) is added to the cylinder forces in
      both.

    Args:
        geom: device geometry.
        gains_p, gains_d: Table I gains (9 each, non-negative).
        weight_compensation_n: upward force on z [N].
        force_rate_feedforward: feed the filtered derivative of the desired cylinder forces
            to the force tracker (``Fdot_d``).
        force_rate_cutoff_hz: cutoff of that derivative's low-pass [Hz].
        period_s: plant sample period [s].
        force_limit_fraction: forwarded to :class:`ForceDistributor`.
        friction_compensation: fraction c in [0, 1] of the modelled seal friction added to the
            desired pneumatic forces (module docstring); 0 = the paper's zero-force backdrive.
        friction_smoothing_mps: velocity scale of the smoothed Coulomb term ``tanh(v / v_0)``
            (larger than the velocity noise, so the compensation does not chatter) [m/s].
        max_gain_scale: ceiling of the reference's gain multipliers.
        engage_ramp_s: fade-in time of a joint group's PD term when it comes under position
            control (module docstring, "Engagement") [s]; 0: none.
        tracker: keyword arguments of :class:`ForceTracker`.
    """

    def __init__(self, geom: Geometry, *, gains_p=TABLE_I_GAINS_P, gains_d=TABLE_I_GAINS_D,
                 weight_compensation_n: float = 60.0, force_rate_feedforward: bool = True,
                 force_rate_cutoff_hz: float = 20.0, period_s: float = SAMPLE_PERIOD_S,
                 force_limit_fraction: float = 0.9, friction_compensation: float = 0.0,
                 friction_smoothing_mps: float = 0.01, max_gain_scale: float = 3.0,
                 engage_ramp_s: float = 0.5, **tracker: object) -> None:
        self.geom = geom
        self._coulomb = np.array([geom.cylinder_spec(i).friction_n for i in range(N_CYL)])
        self._viscous = np.array([geom.cylinder_spec(i).viscous_n_s_per_m
                                  for i in range(N_CYL)])
        self.set_friction_compensation(friction_compensation, friction_smoothing_mps)
        self._fric = np.zeros(N_CYL)
        self._fric_tmp = np.zeros(N_CYL)
        self.period_s = float(period_s)
        self.set_gains(gains_p, gains_d)
        self.set_max_gain_scale(max_gain_scale)
        self.set_engage_ramp(engage_ramp_s)
        #: Step at which PAM (0) / POGO (1) came under position control; -1: not engaged.
        self._engaged_at = [-1, -1]
        self._gp = np.zeros(N_TASK)
        self._gd = np.zeros(N_TASK)
        self.set_weight_compensation(weight_compensation_n)
        self.distributor = ForceDistributor(geom, force_limit_fraction=force_limit_fraction)
        self.tracker = ForceTracker(geom, period_s=period_s, **tracker)
        self.force_rate_feedforward = bool(force_rate_feedforward)
        self.rate = RateFilter(N_CYL, period_s, force_rate_cutoff_hz)
        self.output = ControlOutput()
        self._tau = np.zeros(N_TASK)
        self._xd = np.zeros(N_TASK)
        self._vd = np.zeros(N_TASK)
        self._pd = np.zeros(N_TASK)
        self._zeros = np.zeros(N_CYL)
        self._last_step: int | None = None
        self._last_mode = ''

    # -- run-time settings (validated; a rejected value changes nothing) --
    def set_gains(self, gains_p, gains_d) -> None:
        gp = _vector('gains_p', gains_p, non_negative=True)
        gd = _vector('gains_d', gains_d, non_negative=True)
        self.gains_p, self.gains_d = gp, gd

    def set_max_gain_scale(self, value: float) -> None:
        value = float(value)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f'max_gain_scale must be finite and positive, got {value}')
        self.max_gain_scale = value

    def set_engage_ramp(self, value: float) -> None:
        value = float(value)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f'engage_ramp_s must be finite and non-negative, got {value}')
        self.engage_ramp_s = value

    def set_weight_compensation(self, value: float) -> None:
        value = float(value)
        if not np.isfinite(value) or value < 0:
            raise ConfigError(f'weight_compensation_n must be finite and non-negative, got {value}')
        self.weight_compensation_n = value

    def set_friction_compensation(self, fraction: float, smoothing_mps: float) -> None:
        fraction, smoothing_mps = float(fraction), float(smoothing_mps)
        if not 0.0 <= fraction <= 1.0:
            raise ConfigError(f'friction_compensation must be in [0, 1] (more than the modelled '
                              f'friction would push the person), got {fraction}')
        if not smoothing_mps > 0.0:
            raise ConfigError(f'friction_smoothing_mps must be positive, got {smoothing_mps}')
        self.friction_compensation, self.friction_smoothing_mps = fraction, smoothing_mps


    def reset(self) -> None:
        """Forget the history (valve model, force-rate filter)."""
        self.tracker.reset()
        self.rate.reset()
        self._last_step = None
        self._last_mode = ''
        self._engaged_at[0] = self._engaged_at[1] = -1

    def _engagement(self, group: int, step: int) -> float:
        """Fraction in [0, 1] of the PD term group ``group`` gets at ``step`` (it is under
        position control this step): 0 at the step it engaged, 1 from ``engage_ramp_s`` on."""
        k0 = self._engaged_at[group]
        if k0 < 0 or step < k0:          # engages now (or the plant restarted its count)
            self._engaged_at[group] = k0 = step
        if self.engage_ramp_s <= 0.0:
            return 1.0
        return smoothstep((step - k0) * self.period_s / self.engage_ramp_s)[0]

    # -- the step --
    def _safe(self, out: ControlOutput, reason: str, force_measured: np.ndarray) -> ControlOutput:
        out.mode = MODE_SAFE
        out.reason = reason
        out.reference_used = False
        out.reference_step = 0
        va, vb = self.tracker.close_valves()
        out.valve_a[:] = va
        out.valve_b[:] = vb
        out.task_force_desired[:] = 0.0
        out.force_desired_n[:] = 0.0
        out.force_saturated[:] = False
        out.force_measured_n[:] = force_measured
        np.negative(force_measured, out=out.force_error_n)
        self.rate.reset()
        self._last_mode = MODE_SAFE
        self._engaged_at[0] = self._engaged_at[1] = -1
        return out

    def step_state(self, state: Any, *, armed: bool,
                   reference: Reference | None = None) -> ControlOutput:
        """:meth:`step` on one kinematic state: a :class:`~pam_pogo_core.kinematics.
        KinematicEstimate` or a ``pam_pogo_msgs/KinematicState`` (the same field names; the
        message's Jacobian is flat). The one call of the controller node, the in-process runner
        and :class:`~pam_pogo_core.loop.ControlLoop`."""
        return self.step(
            step=int(state.step), armed=armed, kinematics_valid=bool(state.valid),
            vented=bool(state.vented), position=state.position, velocity=state.velocity,
            length_jacobian=state.length_jacobian.reshape(N_CYL, N_TASK),
            cylinder_length=state.cylinder_length_m, cylinder_velocity=state.cylinder_velocity_mps,
            force_measured=state.cylinder_force_n, pressure_a=state.pressure_a_pa,
            pressure_b=state.pressure_b_pa, supply_pa=float(state.supply_pressure_pa),
            reference=reference)

    def step(self, *, step: int, armed: bool, kinematics_valid: bool, vented: bool,
             position: np.ndarray, velocity: np.ndarray, length_jacobian: np.ndarray,
             cylinder_length: np.ndarray, cylinder_velocity: np.ndarray,
             force_measured: np.ndarray, pressure_a: np.ndarray, pressure_b: np.ndarray,
             supply_pa: float | None = None, reference: Reference | None = None
             ) -> ControlOutput:
        """Compute the valve commands answering plant step ``step``.

        Args:
            armed: the safety node reports ARMED.
            kinematics_valid: the kinematic state's ``valid`` flag.
            vented: the plant reports its relief valves open.
            position, velocity: task state (9,).
            length_jacobian: (10, 9) ``d length_i / d position_j``.
            cylinder_length, cylinder_velocity: (10,) [m], [m/s].
            force_measured: net cylinder forces from the measured pressures (10,) [N] (the
                kinematics' value; reported in the force error).
            pressure_a, pressure_b: chamber pressures (10,) [Pa].
            supply_pa: measured supply pressure [Pa].
            reference: the reference for this step, or None.

        Returns:
            ``self.output`` (overwritten by the next call).
        """
        out = self.output
        gap = 1 if self._last_step is None or step <= self._last_step else step - self._last_step
        self._last_step = step
        out.step = step
        if not armed:
            return self._safe(out, 'safety not armed', force_measured)
        if vented:
            return self._safe(out, 'plant vented', force_measured)
        if not kinematics_valid:
            return self._safe(out, 'kinematics invalid', force_measured)
        if not (np.isfinite(position).all() and np.isfinite(velocity).all()
                and np.isfinite(length_jacobian).all() and np.isfinite(cylinder_velocity).all()
                and np.isfinite(pressure_a).all() and np.isfinite(pressure_b).all()
                and np.isfinite(force_measured).all()):
            # A state flagged valid that is not (another publisher): never act on it.
            return self._safe(out, 'kinematic state not finite', np.nan_to_num(force_measured))
        invalid_reference = reference is not None and not (
            np.isfinite(reference.position).all() and np.isfinite(reference.velocity).all())
        if invalid_reference:
            reference = None                # no position control on a broken reference
        tau = self._tau
        tau[:] = 0.0
        pam_pos = pogo_pos = False
        if reference is not None and (reference.pam_active or reference.pogo_active):
            xd, vd = self._xd, self._vd
            xd[:] = reference.position
            vd[:] = reference.velocity
            gp, gd = self.gains_p, self.gains_d
            if reference.gain_scale_p is not None:
                # The reference's gain multipliers (schedule x assistance), never above the
                # ceiling, never negative, whoever published them.
                # fmax/fmin drop a NaN for the other operand: NaN -> 0.
                gp, gd = self._gp, self._gd
                np.fmax(reference.gain_scale_p, 0.0, out=gp)
                np.fmin(gp, self.max_gain_scale, out=gp)
                np.fmax(reference.gain_scale_d, 0.0, out=gd)
                np.fmin(gd, self.max_gain_scale, out=gd)
                gp *= self.gains_p
                gd *= self.gains_d
            task_pd(position, velocity, xd, vd, gp, gd, out=self._pd)
            if reference.pam_active:
                tau[:N_PAM] = self._pd[:N_PAM]
                tau[:N_PAM] *= self._engagement(0, step)
                pam_pos = True
            if reference.pogo_active:
                tau[N_PAM:] = self._pd[N_PAM:]
                tau[N_PAM:] *= self._engagement(1, step)
                pogo_pos = True
            out.reference_used = True
            out.reference_step = reference.step
        else:
            out.reference_used = False
            out.reference_step = 0
        if not pam_pos:
            self._engaged_at[0] = -1
        if not pogo_pos:
            self._engaged_at[1] = -1
        tau[_Z] += self.weight_compensation_n
        mode = MODE_POSITION if (pam_pos or pogo_pos) else MODE_BACKDRIVE
        out.mode = mode
        if mode == MODE_POSITION:
            out.reason = _REASON_POSITION[(pam_pos, pogo_pos)]
        elif invalid_reference:
            out.reason = REASON_REFERENCE_NOT_FINITE
        else:
            out.reason = 'backdrive: no reference' if reference is None else 'backdrive'
        out.task_force_desired[:] = tau
        f_d = self.distributor.distribute(length_jacobian, tau)
        if self.friction_compensation > 0.0:
            fr = seal_friction(cylinder_velocity, self._coulomb, self._viscous,
                               self.friction_smoothing_mps, out=self._fric, tmp=self._fric_tmp)
            fr *= self.friction_compensation
            f_d += fr
            dist = self.distributor
            dist.saturated |= (f_d > dist.upper_n) | (f_d < dist.lower_n)
            np.clip(f_d, dist.lower_n, dist.upper_n, out=f_d)
        out.force_desired_n[:] = f_d
        out.force_saturated[:] = self.distributor.saturated
        if mode != self._last_mode:
            # A mode switch steps the desired force: no derivative spike into the tracker.
            self.rate.reset()
        self._last_mode = mode
        rate = self.rate.update(f_d, gap)
        if not self.force_rate_feedforward:
            rate = self._zeros
        va, vb = self.tracker.command(f_d, rate, pressure_a, pressure_b, cylinder_length,
                                      cylinder_velocity, supply_pa)
        out.valve_a[:] = va
        out.valve_b[:] = vb
        out.force_measured_n[:] = force_measured
        np.subtract(f_d, force_measured, out=out.force_error_n)
        return out


class ReferenceSelector:
    """Which reference answers kinematic state k (the lockstep rule of ARCHITECTURE.md "Time").

    The replay node publishes the reference for step k+1 while processing step k. For state k:
    the reference whose ``step == k`` if it is there; else, while a reference stream is active
    (one received within ``active_window_s`` of wall time), wait for it up to ``wait_s`` and
    then take the newest one; with no active stream, no reference (never position control on a
    stale one).

    Args:
        wait_s: longest wall-time wait for a late reference [s].
        active_window_s: a stream is active if a reference arrived within this [s].
        capacity: references kept, newest first out.
    """

    USE, WAIT, NONE = 'use', 'wait', 'none'

    def __init__(self, *, wait_s: float = 0.02, active_window_s: float = 0.5,
                 capacity: int = 32) -> None:
        if wait_s < 0 or active_window_s <= 0 or capacity < 1:
            raise ConfigError('reference selector: need wait_s >= 0, active_window_s > 0, '
                              'capacity >= 1')
        self.wait_s = float(wait_s)
        self.active_window_s = float(active_window_s)
        self.capacity = int(capacity)
        self._refs: dict[int, object] = {}
        self._newest_step: int | None = None
        self._last_rx: float | None = None

    def clear(self) -> None:
        self._refs.clear()
        self._newest_step = None
        self._last_rx = None

    def add(self, step: int, reference: object, now: float) -> None:
        """Store a received reference (``now``: wall time [s])."""
        if self._newest_step is not None and step < self._newest_step:
            # One publisher delivers in order: an older step means the replay (or the plant)
            # restarted; what is buffered belongs to the old run.
            self._refs.clear()
            self._newest_step = None
        self._refs[step] = reference
        if self._newest_step is None or step > self._newest_step:
            self._newest_step = step
        self._last_rx = now
        if len(self._refs) > self.capacity:
            del self._refs[min(self._refs)]

    def active(self, now: float) -> bool:
        return self._last_rx is not None and now - self._last_rx <= self.active_window_s

    def choose(self, step: int, now: float, waited: bool,
               armed: bool) -> tuple[str, Reference | None]:
        """:meth:`select`, and the controller's rule on its answer: a reference is acted on
        only while armed (safe, it is still waited for: the replay stays in step with the loop
        and is not behind the moment the workcell arms). Returns the decision and the
        :class:`Reference` to use (None unless USE and armed)."""
        decision, ref = self.select(step, now, waited)
        if decision != self.USE or not armed:
            return decision, None
        return decision, Reference(int(ref.step), bool(ref.pam_active), bool(ref.pogo_active),
                                   ref.position, ref.velocity,
                                   getattr(ref, 'gain_scale_p', None),
                                   getattr(ref, 'gain_scale_d', None))

    def select(self, step: int, now: float, waited: bool) -> tuple[str, object | None]:
        """Decide for kinematic state ``step``.

        Args:
            now: wall time [s].
            waited: the caller already waited ``wait_s`` for this step.

        Returns:
            ``(USE, reference)``, ``(WAIT, None)`` or ``(NONE, None)``.
        """
        ref = self._refs.get(step)
        if ref is not None:
            return self.USE, ref
        if not self.active(now):
            return self.NONE, None
        if not waited and self.wait_s > 0:
            return self.WAIT, None
        return self.USE, self._refs[self._newest_step]


def controller_from_params(geom: Geometry, p: dict) -> Controller:
    """The controller node's controller as its parameters (``p``, names as in
    config/controller.yaml) make it: one definition for the node and the in-process runner."""
    return Controller(
        geom, gains_p=p['gains_p'], gains_d=p['gains_d'],
        weight_compensation_n=p['weight_compensation_n'],
        force_rate_feedforward=p['force_rate_feedforward'],
        force_rate_cutoff_hz=p['force_rate_cutoff_hz'], period_s=p['sample_period_s'],
        force_limit_fraction=p['force_limit_fraction'],
        friction_compensation=p['friction_compensation'],
        friction_smoothing_mps=p['friction_smoothing_mps'],
        max_gain_scale=p['max_gain_scale'], engage_ramp_s=p['engage_ramp_s'],
        force_gain=p['force_gain'],
        pressure_sum_gain=p['pressure_sum_gain'], mean_pressure_pa=p['mean_pressure_pa'],
        pressure_margin_pa=p['pressure_margin_pa'],
        valve_lag_compensation=p['valve_lag_compensation'],
        valve_area_scale=p['valve_area_scale'], piston_area_scale=p['piston_area_scale'],
        dead_volume_scale=p['dead_volume_scale'])
