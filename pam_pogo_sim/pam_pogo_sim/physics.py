"""MuJoCo model of PAM + POGO + the person, and the plant's step loop (dm_control style).

* :func:`build_mjcf` writes the model from ``load_geometry()`` (the one geometry) and a subject:
  world with the pillar's six PAM base sites; the pelvis body with joints slide x, slide y,
  slide z, hinge z (rotation), hinge x (obliquity), hinge y (tilt, passive, soft BWS-harness
  spring), in that order, so its orientation is ``Rz Rx Ry`` (``geometry.pelvis_rotation``);
  the belt ball-joint sites at ``geometry.apex_local_m``; six spatial tendons base -> apex (the
  PAM cylinders, end stops as tendon limits at min/max length); per leg a passive abduction hinge
  (x) at ``geometry.hip_joint_local_m``, the hip flexion hinge (positive forward), thigh, knee
  hinge (positive flexes the shank back) and shank; the POGO hip cylinder from the orthosis mount
  on the abduction link to the thigh, the knee cylinder thigh -> shank. Cylinder forces enter as
  tendon motors (force = ctrl, positive extends). Hard stops (rotation, obliquity) are joint
  limits.
* :class:`Physics` wraps the MuJoCo model and data with named accessors.
* :class:`Plant` is one 2 ms plant step: walker muscles, pneumatics (the shared
  :class:`~pam_pogo_core.pneumatics.CylinderBank`), rigid-body step, sensors.
* :func:`make_plant` is the factory the node (and tests, benchmarks) use.

Masses: the person's segments follow Winter's anthropometric fractions (HAT 0.678, thigh 0.100,
shank + foot 0.061 of body mass). Their weight is carried by the BWS and the stance legs, which
are not simulated: those bodies are gravity-compensated (``gravcomp=1``). The device's moving mass
on the belt (cylinder rods/linkage, ``pam.cylinder.moving_mass_kg`` x 6, plus the belt piece) is
not compensated, so the controller's constant weight compensation (section II.C, 40-80 N) has a
real weight to carry.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from pam_pogo_core.config import load_yaml
from pam_pogo_core.emg import EmgModel, EmgSettings, load_emg_settings
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import (HIP_CYLINDERS, KNEE_CYLINDERS, N_CYL, N_PAM_CYL, N_TASK,
                                    Geometry, pam_capability, pam_lengths)
from pam_pogo_core.pneumatics import CylinderBank, seal_friction
from pam_pogo_core.timing import SAMPLE_PERIOD_S
from pam_pogo_core.walker import BODY_AXES, EFFORT_GROUPS, N_BODY, Subject, Walker
from pam_pogo_core.walker_events import Trip, WalkerScenario

from pam_pogo_sim.sensors import CylinderSensors, FootswitchSensor, SensorSettings

#: Seed-sequence key of the EMG's generator (beside the plant's seed).
_EMG_STREAM = 14
#: 1 kHz EMG on the 2 ms plant step.
_EMG_SAMPLES_PER_STEP = 2
#: Body axes (walker.BODY_AXES) of the legs' hip and knee, in emg.SIDES order (right, left).
_EMG_HIP = np.array([10, 7])
#: walker.EFFORT_GROUPS of the legs, in emg.SIDES order (right, left).
_EMG_LEG_EFFORT = np.array([EFFORT_GROUPS.index('right_leg'), EFFORT_GROUPS.index('left_leg')])
_EMG_KNEE = np.array([11, 8])
#: A fatigue's strength factor reaches the walker when it has moved by more than this (or
#: settles at a plateau): a fade of 0.6 over 120 s updates the gains every 11th step.
_STRENGTH_FACTOR_STEP = 1e-4
#: Slack of the scenario clock against an event time (k dt is not exact in binary) [s].
_EVENT_SLACK_S = 1e-9

# Winter (2009), Biomechanics and Motor Control of Human Movement, table 4.1.
_HAT_FRACTION = 0.678
_THIGH_FRACTION = 0.100
_SHANK_FRACTION = 0.0465
_FOOT_FRACTION = 0.0145
_THIGH_COM = 0.433            # from the hip, fraction of thigh length
_THIGH_GYRATION = 0.323       # about the COM, fraction of thigh length
_SHANK_COM = 0.433
_SHANK_GYRATION = 0.302
_FOOT_BELOW_ANKLE_M = 0.04
# HAT centre of mass relative to the belt origin (the belt sits at the back of the pelvis) [m]
# and its radii of gyration (roll/pitch, yaw) [m]: chosen, typical adult trunk.
_HAT_COM_M = (0.10, 0.0, 0.25)
_HAT_GYRATION_M = (0.25, 0.25, 0.12)
_ORTHOSIS_LINK_KG = 0.2       # POGO abduction link (moving part of the orthosis frame)
_BELT_PIECE_KG = 2.4          # belt piece and ball joints; with 6 x 0.6 kg of rods: 6 kg
_TILT_SPRING_NM_PER_RAD = 40.0  # BWS harness keeps tilt stabilized (section II.A.1)
_TILT_DAMPING_NMS_PER_RAD = 4.0

# qpos/qvel indices (one DOF per joint, order of BODY_AXES)
_Q = {name: i for i, name in enumerate(BODY_AXES)}
# Task axes (9) from [qpos (12), tendon lengths (10)]: x y z rot obl and the hips from qpos,
# the knee axes are the knee cylinder lengths.
_TASK_INDEX = np.array([0, 1, 2, 3, 4, _Q['left_hip'], N_BODY + KNEE_CYLINDERS[0],
                        _Q['right_hip'], N_BODY + KNEE_CYLINDERS[1]])


def _f(x: float) -> str:
    return repr(float(x))


def _v(*xs: float) -> str:
    return ' '.join(_f(x) for x in xs)


def device_moving_mass_kg(geometry_file: str = 'geometry.yaml',
                          belt_piece_kg: float = _BELT_PIECE_KG) -> float:
    """Device mass riding on the belt: six cylinder rods/linkages plus the belt piece [kg]."""
    raw = load_yaml(geometry_file)
    cyl = raw.get('pam', {}).get('cylinder', {})
    per = float(cyl.get('moving_mass_kg', 0.6))
    if not math.isfinite(per) or per < 0:
        raise ConfigError('pam.cylinder.moving_mass_kg must be a non-negative number')
    return N_PAM_CYL * per + belt_piece_kg


def build_mjcf(geom: Geometry, subject: Subject, *, device_mass_kg: float) -> str:
    """MJCF text of the workcell with ``subject`` attached (see the module docstring)."""
    mass = subject.body_mass_kg
    hat = _HAT_FRACTION * mass
    thigh_m = _THIGH_FRACTION * mass
    shank_m = (_SHANK_FRACTION + _FOOT_FRACTION) * mass
    lt, ls = geom.thigh_length_m, geom.shank_length_m
    shank_com = (_SHANK_FRACTION * _SHANK_COM * ls
                 + _FOOT_FRACTION * (ls + _FOOT_BELOW_ANKLE_M)) / (_SHANK_FRACTION + _FOOT_FRACTION)
    thigh_i = thigh_m * (_THIGH_GYRATION * lt) ** 2
    shank_i = shank_m * (_SHANK_GYRATION * ls) ** 2
    gx, gy, gz = _HAT_GYRATION_M
    rot_lim = geom.rotation_limit_rad
    obl_lim = geom.obliquity_limit_rad
    abd = geom.hip_abduction_range_rad
    flex = geom.hip_flexion_range_rad
    knee = geom.knee_flexion_range_rad
    lo_pam, hi_pam = geom.pam_cylinder.min_length_m, geom.pam_cylinder.max_length_m
    lo_pogo, hi_pogo = geom.pogo_cylinder.min_length_m, geom.pogo_cylinder.max_length_m

    base_sites = '\n'.join(f'    <site name="pam_base{i}" pos="{_v(*p)}"/>'
                           for i, p in enumerate(geom.base_points_m))
    apex_sites = '\n'.join(f'      <site name="pam_apex{i}" pos="{_v(*p)}"/>'
                           for i, p in enumerate(geom.apex_local_m))

    def leg(side: str, hip_pos: np.ndarray, abd_axis: str) -> str:
        hp, hc = geom.hip_parent_m, geom.hip_child_m
        kp, kc = geom.knee_parent_m, geom.knee_child_m
        return f'''
      <body name="{side}_abduction" pos="{_v(*hip_pos)}" gravcomp="1">
        <joint name="{side}_abduction" type="hinge" axis="{abd_axis}" limited="true"
               range="{_v(*abd)}"/>
        <inertial pos="0 0 0" mass="{_f(_ORTHOSIS_LINK_KG)}" diaginertia="0.002 0.002 0.002"/>
        <site name="{side}_hip_parent" pos="{_v(hp[0], 0.0, hp[1])}"/>
        <body name="{side}_thigh" gravcomp="1">
          <joint name="{side}_hip" type="hinge" axis="0 -1 0" limited="true" range="{_v(*flex)}"/>
          <inertial pos="{_v(0, 0, -_THIGH_COM * lt)}" mass="{_f(thigh_m)}"
                    diaginertia="{_v(thigh_i, thigh_i, 0.2 * thigh_i)}"/>
          <site name="{side}_hip_child" pos="{_v(hc[0], 0.0, hc[1])}"/>
          <site name="{side}_knee_parent" pos="{_v(kp[0], 0.0, kp[1])}"/>
          <body name="{side}_shank" pos="{_v(0, 0, -lt)}" gravcomp="1">
            <joint name="{side}_knee" type="hinge" axis="0 1 0" limited="true" range="{_v(*knee)}"/>
            <inertial pos="{_v(0, 0, -shank_com)}" mass="{_f(shank_m)}"
                      diaginertia="{_v(shank_i, shank_i, 0.2 * shank_i)}"/>
            <site name="{side}_knee_child" pos="{_v(kc[0], 0.0, kc[1])}"/>
          </body>
        </body>
      </body>'''

    tendons = []
    for i in range(N_PAM_CYL):
        tendons.append(f'''    <spatial name="cyl{i}" limited="true" range="{_v(lo_pam, hi_pam)}">
      <site site="pam_base{i}"/><site site="pam_apex{i}"/>
    </spatial>''')
    for side, hip_i, knee_i in (('left', HIP_CYLINDERS[0], KNEE_CYLINDERS[0]),
                                ('right', HIP_CYLINDERS[1], KNEE_CYLINDERS[1])):
        tendons.append(f'''    <spatial name="cyl{hip_i}" limited="true" range="{_v(lo_pogo, hi_pogo)}">
      <site site="{side}_hip_parent"/><site site="{side}_hip_child"/>
    </spatial>''')
        tendons.append(f'''    <spatial name="cyl{knee_i}" limited="true" range="{_v(lo_pogo, hi_pogo)}">
      <site site="{side}_knee_parent"/><site site="{side}_knee_child"/>
    </spatial>''')
    tendons.sort(key=lambda t: int(t.split('"cyl')[1].split('"')[0]))
    actuators = '\n'.join(f'    <motor name="cyl{i}" tendon="cyl{i}" gear="1" ctrllimited="false"/>'
                          for i in range(N_CYL))
    return f'''<mujoco model="pam_pogo_{subject.id}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{_f(SAMPLE_PERIOD_S)}" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <worldbody>
{base_sites}
    <body name="pelvis" gravcomp="1">
      <joint name="x" type="slide" axis="1 0 0"/>
      <joint name="y" type="slide" axis="0 1 0"/>
      <joint name="z" type="slide" axis="0 0 1"/>
      <joint name="rotation" type="hinge" axis="0 0 1" limited="true" range="{_v(-rot_lim, rot_lim)}"/>
      <joint name="obliquity" type="hinge" axis="1 0 0" limited="true" range="{_v(-obl_lim, obl_lim)}"/>
      <joint name="tilt" type="hinge" axis="0 1 0" stiffness="{_f(_TILT_SPRING_NM_PER_RAD)}"
             damping="{_f(_TILT_DAMPING_NMS_PER_RAD)}"/>
      <inertial pos="{_v(*_HAT_COM_M)}" mass="{_f(hat)}"
                diaginertia="{_v(hat * gx * gx, hat * gy * gy, hat * gz * gz)}"/>
      <body name="belt" gravcomp="0">
        <inertial pos="0 0 0" mass="{_f(device_mass_kg)}" diaginertia="0.05 0.2 0.2"/>
      </body>
{apex_sites}
{leg('left', geom.hip_joint_local_m[0], '1 0 0')}
{leg('right', geom.hip_joint_local_m[1], '-1 0 0')}
    </body>
  </worldbody>
  <tendon>
{chr(10).join(tendons)}
  </tendon>
  <actuator>
{actuators}
  </actuator>
</mujoco>
'''


class Physics:
    """MuJoCo model and data of the workcell with named accessors.

    The state exposed between steps is always consistent: ``mj_step1`` has run, so tendon
    lengths and velocities belong to the current ``qpos``/``qvel``.
    """

    def __init__(self, geom: Geometry, subject: Subject, *, device_mass_kg: float) -> None:
        self.geom = geom
        self.subject = subject
        self.xml = build_mjcf(geom, subject, device_mass_kg=device_mass_kg)
        self.model = m = mujoco.MjModel.from_xml_string(self.xml)
        self.data = d = mujoco.MjData(m)
        if m.nq != N_BODY or m.nv != N_BODY or m.ntendon != N_CYL or m.nu != N_CYL:
            raise RuntimeError('MJCF does not have the expected 12 joints and 10 cylinders')
        self.dt = float(m.opt.timestep)
        self.device_mass_kg = float(device_mass_kg)
        self._belt = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, 'belt')
        self._belt_inertia = m.body_inertia[self._belt].copy()
        # Cached views into mjData (valid for the life of the data).
        self.qpos = d.qpos
        self.qvel = d.qvel
        self.ten_length = d.ten_length
        self.ten_velocity = d.ten_velocity
        self.ctrl = d.ctrl
        self.qfrc_applied = d.qfrc_applied
        self.qfrc_actuator = d.qfrc_actuator
        self._joined = np.zeros(N_BODY + N_CYL)
        self._bad_qacc = d.warning[int(mujoco.mjtWarning.mjWARN_BADQACC)]
        mujoco.mj_step1(m, d)

    # -- configuration --
    def set_device_mass(self, attached: bool) -> None:
        """Put the device's moving mass on the belt (attached) or take it off."""
        m = self.model
        m.body_mass[self._belt] = self.device_mass_kg if attached else 0.0
        m.body_inertia[self._belt] = self._belt_inertia if attached else 0.0

    def set_cylinder_stops(self, pam: bool, pogo: bool) -> None:
        """Enable the cylinder end stops (tendon limits) of attached devices only."""
        lim = self.model.tendon_limited
        lim[:N_PAM_CYL] = 1 if pam else 0
        lim[N_PAM_CYL:] = 1 if pogo else 0

    def person_inertia_matrix(self) -> np.ndarray:
        """The joint-space inertia (12, 12) at the neutral pose without the device [kg, kg m,
        kg m^2] (the walker's internal model: its diagonal, and the segments' coupling)."""
        m = self.model
        scratch = mujoco.MjData(m)
        saved = m.body_mass[self._belt], m.body_inertia[self._belt].copy()
        m.body_mass[self._belt] = 0.0
        m.body_inertia[self._belt] = 0.0
        try:
            mujoco.mj_forward(m, scratch)
            dense = np.zeros((m.nv, m.nv))
            mujoco.mj_fullM(m, scratch, dense)
        finally:
            m.body_mass[self._belt], m.body_inertia[self._belt] = saved
        return dense

    def inertia_product(self, vec: np.ndarray, out: np.ndarray) -> None:
        """``out = M(q) vec`` with the joint-space inertia of the current state."""
        mujoco.mj_mulM(self.model, self.data, out, vec)

    def set_state(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set body position and velocity (12,) and recompute the derived quantities."""
        self.qpos[:] = q
        self.qvel[:] = qd
        mujoco.mj_step1(self.model, self.data)

    # -- accessors --
    def task_state(self, position: np.ndarray, velocity: np.ndarray) -> None:
        """True 9-axis task position and velocity (x y z rot obl, hip L, knee L cylinder
        length, hip R, knee R cylinder length) into the given arrays."""
        buf = self._joined
        buf[:N_BODY] = self.qpos
        buf[N_BODY:] = self.ten_length
        np.take(buf, _TASK_INDEX, out=position)
        buf[:N_BODY] = self.qvel
        buf[N_BODY:] = self.ten_velocity
        np.take(buf, _TASK_INDEX, out=velocity)

    def task_force(self, cylinder_force: np.ndarray, out: np.ndarray) -> None:
        """Generalized force of the cylinders on the 9 task axes (after apply_cylinder_force)."""
        buf = self._joined
        buf[:N_BODY] = self.qfrc_actuator
        buf[N_BODY:] = cylinder_force
        np.take(buf, _TASK_INDEX, out=out)

    def task_jacobian(self) -> np.ndarray:
        """d cylinder length / d task position (10 x 9) at the current state (not for the loop)."""
        m, d = self.model, self.data
        dense = np.zeros((m.ntendon, m.nv))
        mujoco.mju_sparse2dense(dense, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        jac = np.zeros((N_CYL, N_TASK))
        jac[:, :5] = dense[:, :5]
        jac[:, 5] = dense[:, _Q['left_hip']]
        jac[:, 7] = dense[:, _Q['right_hip']]
        jac[KNEE_CYLINDERS[0], 6] = 1.0
        jac[KNEE_CYLINDERS[1], 8] = 1.0
        return jac

    @property
    def tilt(self) -> float:
        return float(self.qpos[_Q['tilt']])

    @property
    def device_force(self) -> np.ndarray:
        """The cylinders' generalized force on the body joints (12,) as last applied (a view)."""
        return self.data.qfrc_actuator

    def apply_cylinder_force(self, force: np.ndarray) -> None:
        """Set the cylinder forces for the coming step and compute their generalized force."""
        self.ctrl[:] = force
        mujoco.mj_fwdActuation(self.model, self.data)

    def step(self, body_force: np.ndarray) -> None:
        """Integrate one step with the set cylinder forces and the person's ``body_force``.

        Raises:
            RuntimeError: the integration diverged. MuJoCo would silently reset the state to
                the model's initial pose; a session must not go on from there unnoticed.
        """
        self.qfrc_applied[:] = body_force
        mujoco.mj_step2(self.model, self.data)
        mujoco.mj_step1(self.model, self.data)
        if self._bad_qacc.number:
            dof = self._bad_qacc.lastinfo
            name = BODY_AXES[dof] if 0 <= dof < N_BODY else str(dof)
            raise RuntimeError(f'MuJoCo integration diverged (bad acceleration of {name}); '
                               'check the subject file and the commanded forces')


@dataclass
class PlantSettings:
    """Runtime settings of the simulated plant (mirrors the node's parameters)."""

    robot_attached: bool = True
    pogo_attached: bool = False
    cadence_scale: float = 1.0
    trainer_assist: float = 0.0
    trainer_at_pelvis: bool = True         # False: the legs' trainers only (PAM at the pelvis)
    lateral_balance: str = 'impedance'     # pam_pogo_core.walker.LATERAL_BALANCE
    footswitch_glitch_rate_hz: float = 0.05
    sensors: SensorSettings = field(default_factory=SensorSettings)


class PlantOutputs:
    """Preallocated sample of the plant: what the sensors report and the ground truth."""

    def __init__(self) -> None:
        self.step = 0
        self.length_m = np.zeros(N_CYL)
        self.pressure_a_pa = np.zeros(N_CYL)
        self.pressure_b_pa = np.zeros(N_CYL)
        self.supply_pressure_pa = 0.0
        self.vented = True
        self.footswitch_left = False
        self.footswitch_right = False
        # surface EMG (pam_pogo_core.emg; None without an emg_file): the block (samples, 12)
        # of the latest step, which started at step emg_step (-1: none yet)
        self.emg: np.ndarray | None = None
        self.emg_step = -1
        # ground truth
        self.position = np.zeros(N_TASK)
        self.velocity = np.zeros(N_TASK)
        self.tilt_rad = 0.0
        self.gait_phase = 0.0
        self.cadence_hz = 0.0
        self.natural_cadence_hz = 0.0
        self.robot_task_force = np.zeros(N_TASK)
        self.robot_power_w = 0.0
        self.perturbation = 0.0
        self.trainer_assist = 0.0
        self.walker_effort = np.ones(len(EFFORT_GROUPS))
        self.trainer_share = np.zeros(len(EFFORT_GROUPS))
        self.step_half_width_m = math.nan                 # foot placement only (walker.py)
        self.learned_device_stiffness_n_per_m = math.nan  # foot placement only
        self.strength_factor = 1.0      # fatigue's factor on the walker's strength (1: none)
        self.robot_attached = True
        self.pogo_attached = False
        self.cylinder_length_true_m = np.zeros(N_CYL)
        self.cylinder_force_n = np.zeros(N_CYL)        # applied: pneumatic + seal friction
        self.pneumatic_force_n = np.zeros(N_CYL)       # from the true chamber pressures


class Plant:
    """One simulated workcell: person, device, pneumatics and sensors, stepped at 2 ms.

    A step (the dm_control pattern, a short fixed sequence): the scripted walker events due
    (:meth:`set_scenario`); the walker's muscle forces from the body state k; the chambers
    integrated over the step under valve command k (volumes and rates at k); the rigid bodies
    integrated with the cylinder forces of sample k; then sample k + 1 (sensors, cylinder
    forces from the new pressures and rates, ground truth).

    Args:
        geom: device geometry.
        subject: the simulated person.
        seed: seed of the one random generator of the run (walker and sensors).
        settings: initial runtime settings.
        device_mass_kg: moving mass of the device on the belt.
    """

    def __init__(self, geom: Geometry, subject: Subject, *, seed: int,
                 settings: PlantSettings | None = None, device_mass_kg: float,
                 emg: EmgSettings | None = None) -> None:
        self.geom = geom
        self.settings = settings or PlantSettings()
        self.rng = np.random.default_rng(seed)
        # The EMG draws from a stream of its own: with or without it, every other sample of the
        # run is the same.
        self.emg_settings = emg
        self._emg_rng = np.random.default_rng((int(seed), _EMG_STREAM))
        self.emg: EmgModel | None = None
        self._leg_phase = np.zeros(2)
        self._leg_effort = np.ones(2)
        self.device_mass_kg = device_mass_kg
        self.bank = CylinderBank(geom)
        self.dt = SAMPLE_PERIOD_S
        self.k = 0
        self.vented = True
        self.out = PlantOutputs()
        self.sensors = CylinderSensors(geom, self.rng, self.settings.sensors)
        self.footswitch = FootswitchSensor(self.rng, self.settings.footswitch_glitch_rate_hz)
        self._parked = np.concatenate([
            pam_lengths(geom, np.zeros(5)),
            [geom.hip_cylinder.length(0.0), geom.knee_cylinder.length(0.0)] * 2])
        self._viscous = np.array([geom.cylinder_spec(i).viscous_n_s_per_m for i in range(N_CYL)])
        self._coulomb = np.array([geom.cylinder_spec(i).friction_n for i in range(N_CYL)])
        self._any_detached = False
        self._attached = np.zeros(N_CYL, dtype=bool)
        self._detached = np.zeros(N_CYL, dtype=bool)
        self._len = np.zeros(N_CYL)
        self._vel = np.zeros(N_CYL)
        self._force = np.zeros(N_CYL)
        self._friction = np.zeros(N_CYL)
        self._tmp = np.zeros(N_CYL)
        self.power_w = 0.0
        self.out.cylinder_length_true_m = self._len     # views, refreshed by every sample
        self.out.cylinder_force_n = self._force
        # Scripted walker events (set_scenario): the scenario, the step its clock started at,
        # the next trip to come, the running trip and the walker cycle count that ends it.
        self.scenario: WalkerScenario | None = None
        self._scenario_k0 = 0
        self._next_trip = 0
        self._trip: Trip | None = None
        self._trip_end_cycle = 0
        self._build_person(subject)
        self._sample()

    # -- person --
    def _build_person(self, subject: Subject) -> None:
        old = getattr(self, 'walker', None)
        self.subject = subject
        self.physics = Physics(self.geom, subject, device_mass_kg=self.device_mass_kg)
        inertia = self.physics.person_inertia_matrix()
        walker = Walker(subject, np.diag(inertia).copy(), self.rng,
                        cadence_scale=self.settings.cadence_scale,
                        trainer_assist=self.settings.trainer_assist,
                        trainer_at_pelvis=self.settings.trainer_at_pelvis,
                        lateral_balance=self.settings.lateral_balance,
                        inertia_product=self.physics.inertia_product,
                        inertia_matrix=inertia)
        check_pattern_in_range(self.geom, subject, walker)
        if old is not None:
            # The scenario goes on with the new person: the fatigue as far as it has come, the
            # running trip's remaining cycles.
            walker.set_strength_factor(old.strength_factor)
            if self._trip is not None:
                self._trip_end_cycle = walker.cycles + max(0, self._trip_end_cycle - old.cycles)
                walker.set_cadence_scale(self.settings.cadence_scale * self._trip.cadence_factor)
        self.walker = walker
        if self.emg_settings is not None:
            self.emg = EmgModel(self.emg_settings, body_weight_n=subject.body_weight_n,
                                bws_fraction=subject.bws_fraction, strength=walker.strength,
                                rng=self._emg_rng, samples_per_step=_EMG_SAMPLES_PER_STEP)
            self.out.emg = self.emg.block
        q0, qd0 = self.walker.initial_state()
        self.physics.set_state(q0, qd0)
        self.set_attached(self.settings.robot_attached, self.settings.pogo_attached)

    def replace_subject(self, subject: Subject) -> None:
        """A new person steps onto the treadmill; device state, time and randomness go on."""
        self._build_person(subject)
        self._sample()

    # -- runtime settings --
    def set_attached(self, robot: bool, pogo: bool) -> None:
        """Attach/detach the PAM belt (condition A: off) and the POGO braces."""
        self.settings.robot_attached = bool(robot)
        self.settings.pogo_attached = bool(pogo)
        self._attached[:N_PAM_CYL] = robot
        self._attached[N_PAM_CYL:] = pogo
        np.logical_not(self._attached, out=self._detached)
        self._any_detached = bool(self._detached.any())
        self.out.robot_attached = self.settings.robot_attached
        self.out.pogo_attached = self.settings.pogo_attached
        self.out.supply_pressure_pa = self.bank.params.supply_pa
        self.physics.set_device_mass(robot)
        self.physics.set_cylinder_stops(robot, pogo)

    def set_cadence_scale(self, value: float) -> None:
        """The user's cadence scale (kept in ``settings``); a running trip's quick steps stay
        quick on top of the new value."""
        trip = 1.0 if self._trip is None else self._trip.cadence_factor
        self.walker.set_cadence_scale(value * trip)
        self.settings.cadence_scale = float(value)

    def set_trainer_assist(self, value: float) -> None:
        self.walker.set_trainer_assist(value)
        self.settings.trainer_assist = float(value)

    def set_trainer_at_pelvis(self, value: bool) -> None:
        self.walker.set_trainer_at_pelvis(value)
        self.settings.trainer_at_pelvis = bool(value)

    def set_scenario(self, scenario: WalkerScenario | None) -> None:
        """Play scripted walker events (:mod:`pam_pogo_core.walker_events`), their clock
        starting now (sim time ``k dt``), or stop them (None: full strength, the user's
        cadence). Setting a scenario again restarts it; a running trip ends."""
        self.scenario = scenario
        self._scenario_k0 = self.k
        self._next_trip = 0
        if self._trip is not None:
            self._trip = None
            self.walker.set_cadence_scale(self.settings.cadence_scale)
        # Every fatigue starts from full strength (a no-op unless a scenario before faded it).
        self.walker.set_strength_factor(1.0)
        self.out.strength_factor = 1.0

    def _play_scenario(self, sc: WalkerScenario) -> None:
        """The scenario's events due at the start of step k (scalar arithmetic, no allocation):
        the fatigue's strength factor, the end of a trip's quick cycles, trips that come due."""
        walker = self.walker
        t = (self.k - self._scenario_k0) * self.dt
        f = sc.strength_factor(t)
        cur = walker.strength_factor
        if f != cur and (abs(f - cur) > _STRENGTH_FACTOR_STEP or sc.is_plateau(f)):
            walker.set_strength_factor(f)
        if self._trip is not None and walker.cycles >= self._trip_end_cycle:
            self._trip = None
            walker.set_cadence_scale(self.settings.cadence_scale)
        trips = sc.trips
        while self._next_trip < len(trips) and t >= trips[self._next_trip].at_s - _EVENT_SLACK_S:
            trip = trips[self._next_trip]
            self._next_trip += 1
            self._trip = trip
            self._trip_end_cycle = walker.cycles + trip.cycles
            walker.set_cadence_scale(self.settings.cadence_scale * trip.cadence_factor)

    def set_glitch_rate(self, rate_hz: float) -> None:
        self.footswitch.set_rate(rate_hz, self.k * self.dt)
        self.settings.footswitch_glitch_rate_hz = float(rate_hz)

    def reseed(self, seed: int) -> None:
        """Restart the random stream (walker and sensors share it) from ``seed``, and the
        EMG's own stream beside it."""
        self.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
        self._emg_rng.bit_generator.state = np.random.default_rng(
            (int(seed), _EMG_STREAM)).bit_generator.state

    # -- the step --
    def step(self, valve_a: np.ndarray, valve_b: np.ndarray, *,
             ideal_force: np.ndarray | None = None) -> PlantOutputs:
        """Advance one 2 ms step under valve command k; return sample k + 1.

        Args:
            valve_a, valve_b: spool commands (10,) in [-1, 1] (clipped); ignored while vented.
            ideal_force: optional (10,) cylinder forces [N] that replace the pneumatic force for
                this step (an ideal force source; seal friction still acts). For studying the
                walker apart from the pneumatics; the chambers are still integrated.
        """
        ph = self.physics
        if ideal_force is not None:
            f = self._force
            np.subtract(ideal_force, self._friction, out=f)
            if self._any_detached:
                f[self._detached] = 0.0
            ph.apply_cylinder_force(f)
            self.power_w = float(np.dot(f, self._vel))
        if self.scenario is not None:
            self._play_scenario(self.scenario)
        phase = self.walker.phase
        tau = self.walker.step(ph.qpos, ph.qvel, self.person_power_w(), self.dt,
                               ph.device_force)
        if self.emg is not None:
            # The person's own muscles in this step, before the body moves on.
            if self.emg.strength != self.walker.strength:
                self.emg.set_strength(self.walker.strength)      # fatigue: the ankle too
            own = self.walker.active_torque(ph.qpos, ph.qvel)
            lp = self._leg_phase
            lp[0] = phase - self.subject.right_heel_strike_phase
            lp[1] = lp[0] - 0.5
            lp %= 1.0
            effort = self._leg_effort
            np.take(self.walker.effort, _EMG_LEG_EFFORT, out=effort)
            self.emg.step(lp, own[_EMG_HIP], own[_EMG_KNEE], effort)
            self.out.emg_step = self.k
        self.bank.step(self._len, self._vel, valve_a, valve_b, self.vented, self.dt)
        ph.step(tau)
        self.k += 1
        self._sample()
        return self.out

    def person_power_w(self) -> float:
        """Power the device delivers into the person at the belt and, with POGO strapped on,
        at the legs: all its cylinder forces (pneumatic less seal friction), less what goes into
        carrying and accelerating the device's own moving mass.

        The person reacts to its low-passed resisting part (walker docstring; section V). Seal
        friction is in: a backdriven device drags, and the paper's participants took "shorter
        and quicker steps on average when they were attached to the device", so the cadence
        taught in backdrive is quicker than the one they settle into when the device assists.
        The mass terms are out: they swing the power by about +-10 W within a step (the
        controller's constant weight compensation, II.C, lifts the device) with no net effect.
        """
        if not self.settings.robot_attached:
            return self.power_w
        ph = self.physics
        v, a = ph.qvel, ph.data.qacc
        carry = self.device_mass_kg * (9.81 * v[2] + a[0] * v[0] + a[1] * v[1] + a[2] * v[2])
        return self.power_w - carry

    def _sample(self) -> None:
        ph = self.physics
        out = self.out
        # Cylinder kinematics; a detached device is parked on its stand.
        np.copyto(self._len, ph.ten_length)
        np.copyto(self._vel, ph.ten_velocity)
        if self._any_detached:
            np.copyto(self._len, self._parked, where=self._detached)
            self._vel[self._detached] = 0.0
        # Force of sample k (acts during step k): chambers less seal friction
        # F = F_pneu - (F_c tanh(v / v0) + b v).
        pneu = self.bank.force()
        fr = seal_friction(self._vel, self._coulomb, self._viscous, out=self._friction,
                           tmp=self._tmp)
        f = self._force
        np.subtract(pneu, fr, out=f)
        if self._any_detached:
            f[self._detached] = 0.0
        ph.apply_cylinder_force(f)
        self.power_w = float(np.dot(f, self._vel))
        # Sensors.
        out.step = self.k
        out.vented = self.vented
        self.sensors.sample(self._len, self.bank.p, out.length_m, out.pressure_a_pa,
                            out.pressure_b_pa)
        walker = self.walker
        left, right = walker.heel_loaded()
        out.footswitch_left, out.footswitch_right = self.footswitch.sample(
            self.k * self.dt, left, right)
        # Ground truth.
        ph.task_state(out.position, out.velocity)
        out.tilt_rad = ph.tilt
        out.gait_phase = walker.phase
        out.cadence_hz = walker.cadence_hz
        out.natural_cadence_hz = walker.natural_cadence_hz
        ph.task_force(f, out.robot_task_force)
        out.robot_power_w = self.power_w
        out.perturbation = walker.perturbation
        out.trainer_assist = walker.trainer_assist
        np.copyto(out.walker_effort, walker.effort)
        np.copyto(out.trainer_share, walker.trainer_share)
        out.step_half_width_m = walker.step_half_width_m
        out.learned_device_stiffness_n_per_m = walker.device_stiffness
        out.strength_factor = walker.strength_factor
        out.pneumatic_force_n = pneu


def check_pattern_in_range(geom: Geometry, subject: Subject, walker: Walker) -> None:
    """Refuse a subject whose nominal leg pattern leaves the joint ranges of the geometry.

    Raises:
        ConfigError: naming the subject, the axis and the range.
    """
    phis = np.linspace(0.0, 1.0, 200, endpoint=False)
    ranges = {'left_hip': geom.hip_flexion_range_rad, 'right_hip': geom.hip_flexion_range_rad,
              'left_knee': geom.knee_flexion_range_rad, 'right_knee': geom.knee_flexion_range_rad,
              'left_abduction': geom.hip_abduction_range_rad,
              'right_abduction': geom.hip_abduction_range_rad,
              'rotation': (-geom.rotation_limit_rad, geom.rotation_limit_rad),
              'obliquity': (-geom.obliquity_limit_rad, geom.obliquity_limit_rad)}
    vals = walker.nominal_pattern(phis)
    for name, (lo, hi) in ranges.items():
        col = vals[:, _Q[name]]
        if col.min() < lo or col.max() > hi:
            axis = name.split('_', 1)[-1]
            raise ConfigError(f'subject {subject.id}: pattern.{axis} spans '
                              f'[{col.min():.3f}, {col.max():.3f}] rad, outside the range '
                              f'[{lo}, {hi}] rad of geometry.yaml')


def make_plant(subject: Subject | str, *, seed: int = 0, geometry_file: str = 'geometry.yaml',
               settings: PlantSettings | None = None,
               belt_piece_kg: float = _BELT_PIECE_KG) -> Plant:
    """Build a plant for ``subject`` (a Subject or a subject file name) from the geometry file.

    Raises:
        ConfigError: invalid geometry or subject file, naming the key.
    """
    from pam_pogo_core.geometry import load_geometry
    from pam_pogo_core.walker import load_subject
    geom = load_geometry(geometry_file)
    subj = load_subject(subject) if isinstance(subject, str) else subject
    return Plant(geom, subj, seed=seed, settings=settings,
                 device_mass_kg=device_moving_mass_kg(geometry_file, belt_piece_kg))


def plant_from_params(p: dict) -> Plant:
    """The plant node's plant as its parameters (``p``, names as in config/plant.yaml) make it:
    one definition for the node and the in-process runner.

    Raises:
        ConfigError: invalid geometry, subject or scenario file, naming the key.
    """
    from pam_pogo_core.geometry import load_geometry
    from pam_pogo_core.walker import load_subject
    from pam_pogo_core.walker_events import load_scenario
    settings = PlantSettings(
        robot_attached=bool(p['robot_attached']), pogo_attached=bool(p['pogo_attached']),
        cadence_scale=float(p['walker.cadence_scale']),
        trainer_assist=float(p['walker.trainer_assist']),
        trainer_at_pelvis=bool(p['walker.trainer_at_pelvis']),
        lateral_balance=str(p['walker.lateral_balance']),
        footswitch_glitch_rate_hz=float(p['footswitch_glitch_rate_hz']),
        sensors=SensorSettings(
            length_noise_sd_m=p['length_noise_sd_m'],
            pressure_noise_sd_pa=p['pressure_noise_sd_pa'],
            length_adc_bits=p['length_adc_bits'], pressure_adc_bits=p['pressure_adc_bits'],
            pressure_full_scale_pa=p['pressure_sensor_full_scale_pa']))
    emg_file = str(p.get('emg_file', ''))
    plant = Plant(load_geometry(p['geometry_file']), load_subject(p['subject_file']),
                  seed=p['seed'], settings=settings,
                  device_mass_kg=device_moving_mass_kg(p['geometry_file'], p['belt_piece_kg']),
                  emg=load_emg_settings(emg_file) if emg_file else None)
    scenario_file = str(p.get('walker.scenario_file', ''))
    if scenario_file:
        plant.set_scenario(load_scenario(scenario_file))     # its clock from step 0
    return plant


#: The plant parameters settable at run time that change the simulated world (the others are
#: the node's transport: timeouts, the hold).
WORLD_PARAMETERS = ('subject_file', 'seed', 'walker.cadence_scale', 'walker.trainer_assist',
                    'walker.trainer_at_pelvis', 'walker.scenario_file', 'robot_attached',
                    'pogo_attached', 'footswitch_glitch_rate_hz',
                    'length_noise_sd_m', 'pressure_noise_sd_pa', 'length_adc_bits',
                    'pressure_adc_bits', 'pressure_sensor_full_scale_pa')


def apply_world_parameters(plant: Plant, new: dict) -> None:
    """Apply accepted run-time values of :data:`WORLD_PARAMETERS` (others in ``new`` are
    ignored) in the order given; attachment last, as one change of both flags."""
    from pam_pogo_core.walker import load_subject
    from pam_pogo_core.walker_events import load_scenario
    sensors = plant.sensors.settings
    for name, value in new.items():
        if name == 'subject_file':
            plant.replace_subject(load_subject(value))
        elif name == 'walker.scenario_file':
            # Its clock starts now; setting the same file again restarts it.
            plant.set_scenario(load_scenario(value) if value else None)
        elif name == 'seed':
            plant.reseed(int(value))
        elif name == 'walker.cadence_scale':
            plant.set_cadence_scale(float(value))
        elif name == 'walker.trainer_assist':
            plant.set_trainer_assist(float(value))
        elif name == 'walker.trainer_at_pelvis':
            plant.set_trainer_at_pelvis(bool(value))
        elif name == 'footswitch_glitch_rate_hz':
            plant.set_glitch_rate(float(value))
        elif name in ('length_noise_sd_m', 'pressure_noise_sd_pa', 'length_adc_bits',
                      'pressure_adc_bits'):
            setattr(sensors, name, value)
            plant.sensors.configure()
        elif name == 'pressure_sensor_full_scale_pa':
            sensors.pressure_full_scale_pa = float(value)
            plant.sensors.configure()
    if 'robot_attached' in new or 'pogo_attached' in new:
        plant.set_attached(bool(new.get('robot_attached', plant.settings.robot_attached)),
                           bool(new.get('pogo_attached', plant.settings.pogo_attached)))


def pam_force_capability(geom: Geometry, direction: np.ndarray, *,
                         pose: np.ndarray | None = None,
                         supply_gauge_pa: float | None = None) -> float:
    """Largest pure force [N] PAM can apply on the belt along ``direction`` (section II.A.1).

    The moments about rotation and obliquity held at zero, so the force is a pure force
    (:func:`pam_pogo_core.geometry.pam_capability` of a unit force wrench).

    Args:
        geom: device geometry.
        direction: (3,) force direction in pam_base (normalized here).
        pose: (5,) pelvis pose; default neutral.
        supply_gauge_pa: default the geometry's supply pressure.
    """
    d = np.zeros(5)
    d[:3] = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    return pam_capability(geom, d, pose=pose, supply_gauge_pa=supply_gauge_pa)
