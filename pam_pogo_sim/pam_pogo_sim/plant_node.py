"""Simulated plant node (``ros2 run pam_pogo_sim plant``): the hardware contract in simulation.

A thin adapter around :class:`pam_pogo_sim.physics.Plant` (MuJoCo model of PAM + POGO + the
walker, pneumatics, sensors). Every 2 ms step it publishes ``/clock`` (lockstep only),
``/pam/cylinder_states``, ``/pam/footswitches`` and ``/sim/ground_truth``; it applies
``/pam/valve_commands`` and obeys ``/pam/vent``.

Time (parameter ``lockstep``, read-only, default true), docs/ARCHITECTURE.md "Time": in
lockstep sample k is published and the plant steps only on the ``ValveCommands`` of step k
(and, armed, the safety heartbeat of step k), with wall-clock timeouts that tell a dead node
from a slow one (``lockstep_timeout_s`` the controller, ``lockstep_heartbeat_timeout_s`` the
safety node) and ``hold_at_step`` for clients that change things at a chosen step; in
realtime a 500 Hz wall timer steps with the newest command and the deadlines are counted
(missed, late, never answered: ``CylinderStates.missed_cycles`` and ``/diagnostics``).

Venting (fail-safe), docs/SAFETY.md: the plant starts vented and stays vented until
``/plant/reset_vent`` while the safety heartbeat is alive; a ``VentCommand`` (or a heartbeat
whose vent count rose) vents at once, each numbered command applied once
(:class:`pam_pogo_core.safety.VentCount`); once armed, the dead-man vents when the heartbeat
stops for ``deadman_timeout_s``.

Parameters: values in ``config/plant.yaml``, what each means in its ``declare`` below
(``ros2 param describe``); validated at start-up and on set, rejected with a reason.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from pam_pogo_common import qos
from pam_pogo_common.lifecycle import ManagedNode
from pam_pogo_common.node_main import run_node
from pam_pogo_common.writers import SingleWriterWatch
from pam_pogo_common.params import (Validator, declare, in_range, integer, loadable, one_of,
                                    make_validator, validate_startup)
from pam_pogo_core import topics
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_CYL, load_geometry
from pam_pogo_core.safety import VentCount
from pam_pogo_core.walker import LATERAL_BALANCE, load_subject
from pam_pogo_core.walker_events import load_scenario
from pam_pogo_core.emg import CHANNELS as EMG_CHANNELS
from pam_pogo_core.emg import load_emg_settings
from pam_pogo_msgs.msg import (CylinderStates, EmgBlock, Footswitches, GroundTruth, Heartbeat,
                               ValveCommands, VentCommand)
from pam_pogo_core.timing import SAMPLE_PERIOD_S, set_stamp_ns, stamp_ns, step_ns
from pam_pogo_sim.physics import (Plant, apply_world_parameters, check_pattern_in_range,
                                  plant_from_params)

_WARN_PERIOD_S = 2.0
_REALTIME_MAX_CATCH_UP = 25     # steps (50 ms) one late timer tick may catch up
_WRITER_CHECK_PERIOD_S = 0.1    # graph introspection of the command streams' writers
_DIAGNOSTICS_PERIOD_S = 1.0     # the deadline counts on /diagnostics (wall time)
# Lockstep, before the first command ever: sample k is re-published this often (or every
# lockstep_timeout_s if shorter), so a reader that matched after it went out gets it soon; the
# wall-clock checks run at least this often (a quarter of lockstep_timeout_s if shorter).
_REPUBLISH_PERIOD_S = 0.25
_LOCKSTEP_TICK_S = 0.05


def parameter_rules(geometry_file: str) -> dict[str, Validator]:
    """The validated parameters and their rules (the node's, and the in-process runner's)."""
    supply = load_geometry(geometry_file).supply_pressure_pa
    return {
        'belt_piece_kg': in_range(0.0, 50.0),
        'emg_file': loadable(load_emg_settings, empty_ok=True),
        'subject_file': _subject_rule(geometry_file),
        'seed': integer(0, 2 ** 63 - 1),
        'walker.cadence_scale': in_range(0.5, 1.5),
        'walker.trainer_assist': in_range(0.0, 1.0),
        'walker.scenario_file': loadable(load_scenario, empty_ok=True),
        'walker.lateral_balance': one_of(*LATERAL_BALANCE),
        'footswitch_glitch_rate_hz': in_range(0.0, 10.0),
        'length_noise_sd_m': in_range(0.0, 1.0e-3),
        'pressure_noise_sd_pa': in_range(0.0, 2.0e4),
        'length_adc_bits': integer(8, 24),
        'pressure_adc_bits': integer(8, 24),
        'pressure_sensor_full_scale_pa': in_range(supply, 5.0e6),
        'lockstep_timeout_s': in_range(0.001, 60.0),
        'lockstep_heartbeat_timeout_s': in_range(0.001, 60.0),
        'deadman_timeout_s': in_range(SAMPLE_PERIOD_S, 10.0),
        'lockstep_heartbeat_lag_steps': integer(0, 5000),
        'command_timeout_s': in_range(SAMPLE_PERIOD_S, 10.0),
        'hold_at_step': integer(-1, 2 ** 62),
    }


def combination_problem(p: dict[str, Any]) -> str:
    """Why the start-up values cannot go together, or '' (absent names: their defaults)."""
    if p.get('pogo_attached', False) and not p.get('robot_attached', True):
        return 'pogo_attached needs robot_attached (POGO is an attachment to PAM, section II.A.2)'
    if not p.get('lockstep', True) and p.get('hold_at_step', -1) != -1:
        return ('hold_at_step is lockstep only (a realtime plant follows the wall clock); leave '
                'it at -1')
    return ''


def _subject_rule(geometry_file: str):
    def check(value: object) -> str | None:
        try:
            subject = load_subject(str(value))
            _check_subject(geometry_file, subject)
        except ConfigError as exc:
            return str(exc)
        return None
    return check


def _check_subject(geometry_file: str, subject) -> None:
    from pam_pogo_core.walker import N_BODY, Walker
    walker = Walker(subject, np.ones(N_BODY), np.random.default_rng(0))
    check_pattern_in_range(load_geometry(geometry_file), subject, walker)


def fill_emg(out, msg: EmgBlock) -> None:
    """The plant's latest EMG block (``Plant.out.emg``, started at step ``out.emg_step``) into
    its message (also used by the in-process runner); ``channel_names`` and the rate are set
    once by :func:`emg_message`."""
    set_stamp_ns(msg.header.stamp, step_ns(out.emg_step))
    msg.step = out.emg_step
    msg.samples_per_channel = out.emg.shape[0]
    msg.data = out.emg.ravel()


def emg_message(sample_rate_hz: float) -> EmgBlock:
    """An EmgBlock with the channel names and rate filled."""
    msg = EmgBlock()
    msg.channel_names = list(EMG_CHANNELS)
    msg.sample_rate_hz = float(sample_rate_hz)
    return msg


def fill_samples(out, stamp, missed_cycles: int, cyl: CylinderStates, fs: Footswitches,
                 gt: GroundTruth) -> None:
    """The plant's outputs of one step (``Plant.out``) into its three sample messages (also
    used by the in-process runner)."""
    k = out.step
    cyl.header.stamp = stamp
    cyl.step = k
    np.copyto(cyl.length_m, out.length_m)
    np.copyto(cyl.pressure_a_pa, out.pressure_a_pa)
    np.copyto(cyl.pressure_b_pa, out.pressure_b_pa)
    cyl.supply_pressure_pa = out.supply_pressure_pa
    cyl.vented = bool(out.vented)
    cyl.missed_cycles = missed_cycles
    fs.header.stamp = stamp
    fs.step = k
    fs.left = bool(out.footswitch_left)
    fs.right = bool(out.footswitch_right)
    gt.header.stamp = stamp
    gt.step = k
    np.copyto(gt.position, out.position)
    np.copyto(gt.velocity, out.velocity)
    gt.pelvis_tilt_rad = float(out.tilt_rad)
    gt.gait_phase = float(out.gait_phase)
    gt.cadence_hz = float(out.cadence_hz)
    gt.natural_cadence_hz = float(out.natural_cadence_hz)
    np.copyto(gt.robot_task_force, out.robot_task_force)
    gt.robot_power_w = float(out.robot_power_w)
    gt.perturbation = float(out.perturbation)
    gt.trainer_assist = float(out.trainer_assist)
    np.copyto(gt.walker_effort, out.walker_effort)
    np.copyto(gt.trainer_share, out.trainer_share)
    gt.step_half_width_m = float(out.step_half_width_m)
    gt.learned_device_stiffness_n_per_m = float(out.learned_device_stiffness_n_per_m)
    gt.robot_attached = bool(out.robot_attached)
    gt.pogo_attached = bool(out.pogo_attached)


class PlantNode(ManagedNode):
    """ROS adapter of the simulated plant (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__('plant')
        self._declare_parameters()
        self.plant: Plant | None = None

    def configure_node(self) -> None:
        self._rules = parameter_rules(self.get_parameter('geometry_file').value)
        validate_startup(self, self._rules)
        why = combination_problem({name: self._p(name) for name in
                                   ('pogo_attached', 'robot_attached', 'lockstep', 'hold_at_step')})
        if why:
            raise ValueError(f'plant: {why}')
        self.lockstep = bool(self._p('lockstep'))
        self.plant = plant_from_params({name: self._p(name) for name in self._names})
        self._lockstep_timeout = float(self._p('lockstep_timeout_s'))
        self._hb_timeout = float(self._p('lockstep_heartbeat_timeout_s'))
        self._deadman_s = float(self._p('deadman_timeout_s'))
        self._hb_lag_steps = int(self._p('lockstep_heartbeat_lag_steps'))
        self._command_timeout_s = float(self._p('command_timeout_s'))
        self._check_each = make_validator(self._rules)
        self.on_set_parameters(self._on_set_parameters)

        # Lockstep / dead-man state.
        self._va = np.zeros(N_CYL)
        self._vb = np.zeros(N_CYL)
        self._closed = np.zeros(N_CYL)
        self._commands_flowing = False
        self._pending = False              # command k received, waiting for the heartbeat
        self._missed = False               # ... or none came in time: step k with valves closed
        self._published_wall = 0.0
        self._command_wall = -math.inf     # wall time of the newest valve command (realtime)
        self._hb_step = -1                 # newest Heartbeat.step (lockstep)
        self._hb_rx_step = -1              # plant step when the newest heartbeat arrived
        self._hb_rx_wall = -math.inf       # wall time of the newest heartbeat (lockstep)
        self._vent_count = VentCount()     # each numbered vent command applied once
        self._hold_at = int(self._p('hold_at_step')) if self.lockstep else -1
        self._release = self.create_guard_condition(self._on_release)
        self._last_vent_key: tuple | None = None
        self.stats = {'stale_commands': 0, 'missed_commands': 0, 'republished': 0,
                      'bad_commands': 0, 'deadman_vents': 0, 'overruns': 0,
                      'stale_command_steps': 0, 'writer_vents': 0, 'no_controller_steps': 0}
        # Realtime deadline accounting (module docstring): cycles stepped, cycles stepped without
        # their command, commands that came after their deadline, the current and longest runs.
        self._cmd_step = -1                # step of the newest valve command taken (realtime)
        self.deadlines = {'cycles': 0, 'missed': 0, 'late': 0, 'run': 0, 'longest_run': 0}

        # Preallocated messages.
        self._clock_msg = ClockMsg()
        self._cyl_msg = CylinderStates()
        self._cyl_msg.header.frame_id = 'pam_base'
        self._fs_msg = Footswitches()
        self._gt_msg = GroundTruth()
        self._gt_msg.header.frame_id = 'pam_base'

        # No QoS event handlers on the plant's own endpoints: each is a waitable the
        # single-threaded executor rebuilds into its wait set on every wake-up (about 40 % of
        # its per-step cost here). The peers' default handlers still report incompatible QoS.
        quiet_pub = dict(event_callbacks=PublisherEventCallbacks(use_default_callbacks=False))
        quiet_sub = dict(event_callbacks=SubscriptionEventCallbacks(use_default_callbacks=False))
        self._clock_pub = self.create_publisher(ClockMsg, topics.CLOCK, qos.LOOP_WRITER, **quiet_pub) \
            if self.lockstep else None
        self._cyl_pub = self.create_publisher(CylinderStates, topics.CYLINDER_STATES, qos.LOOP_WRITER,
                                              **quiet_pub)
        self._fs_pub = self.create_publisher(Footswitches, topics.FOOTSWITCHES, qos.LOOP_WRITER,
                                             **quiet_pub)
        self._gt_pub = self.create_publisher(GroundTruth, topics.GROUND_TRUTH, qos.LOOP_WRITER,
                                             **quiet_pub)
        self._emg_pub = None
        if self.plant.emg is not None:
            self._emg_pub = self.create_publisher(EmgBlock, topics.EMG, qos.LOOP_WRITER,
                                                  **quiet_pub)
            self._emg_msg = emg_message(self.plant.emg.s.sample_rate_hz)
        # The plant is the root of the loop: it needs none of its inputs to activate (a
        # missing controller means closed valves, a missing safety node a vented plant).
        self._valve_sub = self.add_input(ValveCommands, topics.VALVE_COMMANDS, self._on_valves,
                                         qos.LOOP, required=False, **quiet_sub)
        self.add_input(VentCommand, topics.VENT, self._on_vent, qos.LATCHED, required=False,
                       **quiet_sub)
        self.add_input(Heartbeat, topics.SAFETY_HEARTBEAT, self._on_heartbeat, qos.LOOP,
                       required=False, **quiet_sub)
        self.create_service(Trigger, topics.PLANT_RESET_VENT, self._on_reset_vent)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.EVENTS,
                                               **quiet_pub)
        self._diag_msg = DiagnosticArray(status=[DiagnosticStatus(
            name='plant: loop deadlines', hardware_id='pam_pogo_sim')])
        self._writers = SingleWriterWatch(self, (topics.VALVE_COMMANDS, topics.VENT,
                                                 topics.SAFETY_HEARTBEAT))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._writer_timer = self.create_timer(_WRITER_CHECK_PERIOD_S, self._check_writers,
                                               clock=steady)
        self._diag_timer = self.create_timer(_DIAGNOSTICS_PERIOD_S, self._publish_diagnostics,
                                             clock=steady)
        self._rt_stamp = self._clock_msg.clock     # a Time to reuse (no /clock in realtime)
        if self.lockstep:
            self._timer = self.create_timer(self._lockstep_tick_s(), self._on_lockstep_timer,
                                            clock=steady)
        else:
            self._timer = self.create_timer(SAMPLE_PERIOD_S, self._on_realtime_timer, clock=steady)
        self._timer.cancel()                      # runs while active
        self.get_logger().info(
            f'plant configured: subject {self.plant.subject.id}, '
            f'{"lockstep" if self.lockstep else "realtime"}, '
            f'robot {"attached" if self.plant.settings.robot_attached else "detached"}, POGO '
            f'{"attached" if self.plant.settings.pogo_attached else "detached"}, vented until '
            f'{topics.PLANT_RESET_VENT}')

    def activate_node(self) -> None:
        self._rt_t0 = time.monotonic()
        self._rt_k0 = -self.plant.k
        self._rt_stamp0_ns = self.get_clock().now().nanoseconds   # sample k of activation
        self._commands_flowing = False
        self._pending = False
        self._missed = False
        self._timer.reset()
        self._publish()
        self.get_logger().info(f'plant active at step {self.plant.k}: publishing')

    def deactivate_node(self) -> None:
        # Like a driver stopped on a rig: nothing more is commanded, the relief valves open.
        self._timer.cancel()
        self._pending = False
        self._missed = False
        if self.plant is not None and not self.plant.vented:
            self.plant.vented = True
            self._log_stderr(f'VENTED at step {self.plant.k}: plant deactivated')

    def cleanup_node(self) -> None:
        if self.plant is not None:
            self._log_stderr(self._stats_line())
        self.plant = None

    # -- parameters --
    def _p(self, name: str):
        return self.get_parameter(name).value

    def _declare_parameters(self) -> None:
        self._names: list[str] = []

        def d(node, name, *args, **kw):
            self._names.append(name)
            return declare(node, name, *args, **kw)
        d(self, 'lockstep', True, 'true: step when the command for the step arrived, publish '
          '/clock (sim time); false: 500 Hz wall timer, newest command', read_only=True)
        d(self, 'geometry_file', 'geometry.yaml', 'device geometry and pneumatics (one source)',
          read_only=True)
        d(self, 'emg_file', 'emg.yaml', 'simulated surface EMG (config/emg.yaml), published on '
          '/pam/emg; empty: none', read_only=True)
        d(self, 'belt_piece_kg', 2.4, 'mass of the belt piece riding with the cylinder rods on '
          'the pelvis (device moving mass = 6 x pam.cylinder.moving_mass_kg + this) [kg]',
          read_only=True)
        d(self, 'subject_file', 'subjects/SCI2.yaml', 'simulated person (config/subjects/*.yaml); '
          'setting it at run time puts a new person on the treadmill')
        d(self, 'seed', 0, 'seed of the one random generator of the run (walker and sensors); '
          'setting it restarts the stream')
        d(self, 'walker.cadence_scale', 1.0, 'multiplies the walker\'s natural cadence [1]')
        d(self, 'walker.trainer_assist', 0.0, 'trainer assistance level [0..1]')
        d(self, 'walker.trainer_at_pelvis', True, 'whether a trainer holds the pelvis as well as '
          'the legs (false: the legs only, PAM in the pelvis trainer\'s place, as in the paper\'s '
          'condition E)')
        d(self, 'walker.scenario_file', '', "walker events (fatigue, trips) YAML; times count from "
          "when it is set; '' none")
        d(self, 'walker.lateral_balance', 'impedance', 'how the simulated people balance '
          'sideways: impedance (held to their pattern), foot_placement (an inverted pendulum '
          'steered by where they step) or hip_and_foot (the stance hip holds a share of the '
          'pattern as strong as they are, stepping the rest; pam_pogo_core.walker)', read_only=True)
        d(self, 'robot_attached', True, 'PAM belt attached to the walker (false: condition A)')
        d(self, 'pogo_attached', False, 'POGO braces attached to the legs (false: conditions A-D)')
        d(self, 'footswitch_glitch_rate_hz', 0.05, 'mean rate of footswitch glitches (spurious '
          'toggles, missed strikes) [1/s]')
        d(self, 'length_noise_sd_m', 5.0e-5, 'potentiometer noise, standard deviation [m]')
        d(self, 'pressure_noise_sd_pa', 300.0, 'pressure transducer noise, standard deviation [Pa]')
        d(self, 'length_adc_bits', 12, 'potentiometer ADC resolution over the stroke [bit]')
        d(self, 'pressure_adc_bits', 12, 'pressure ADC resolution over the full scale [bit]')
        d(self, 'pressure_sensor_full_scale_pa', 700000.0, 'pressure transducer range, absolute '
          '[Pa]')
        d(self, 'lockstep_timeout_s', 3.0, 'lockstep: wall time the controller may be silent '
          'before it counts as dead: the plant then steps with the valves closed (a missed '
          'cycle) [s]')
        d(self, 'lockstep_heartbeat_timeout_s', 3.0, 'lockstep: wall time the plant waits for '
          'the safety heartbeat of the step it is to take before it counts the safety node as '
          'dead: armed, it then vents (its dead-man) and steps on; vented, it waits only while '
          'heartbeats come this often [s]')
        d(self, 'deadman_timeout_s', 0.02, 'vent when the safety heartbeat is older than this on '
          'the plant\'s clock (once armed) [s]')
        d(self, 'lockstep_heartbeat_lag_steps', 0, 'lockstep, armed: the plant steps k only once '
          'a safety heartbeat for step >= k - this has arrived (0: the safety node has judged '
          'every sample before the next step, so a vent lands on the same step in every run); '
          'at most deadman_timeout_s of steps')
        d(self, 'hold_at_step', -1, 'lockstep: do not step past this step until it is set '
          'again (a client changes things at the same step in every run); -1: never hold; '
          'set to the step it is held at: that step\'s samples are published again')
        d(self, 'command_timeout_s', 0.01, 'realtime: a valve command older than this (wall '
          'time) is not applied any more, the valves close (a dead or inactive controller) [s]')


    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate every value, then the combination; apply only if all pass."""
        result = self._check_each(params)
        if not result.successful:
            return result
        new = {p.name: p.value for p in params}
        if not self.lockstep and new.get('hold_at_step', -1) != -1:
            return SetParametersResult(successful=False, reason='hold_at_step: lockstep only (a '
                                       'realtime plant follows the wall clock)')
        robot = new.get('robot_attached', self.plant.settings.robot_attached)
        pogo = new.get('pogo_attached', self.plant.settings.pogo_attached)
        if pogo and not robot:
            return SetParametersResult(
                successful=False, reason='pogo_attached needs robot_attached (POGO is an '
                'attachment to PAM, section II.A.2): attach the belt first or detach both')
        self._apply(new, robot, pogo)
        return result

    def _apply(self, new: dict, robot: bool, pogo: bool) -> None:
        """Apply accepted parameter values."""
        apply_world_parameters(self.plant, new)
        if 'subject_file' in new:
            self.get_logger().info(f'new subject on the treadmill: {self.plant.subject.id}')
        for name, value in new.items():
            if name == 'lockstep_timeout_s':
                self._lockstep_timeout = float(value)
            elif name == 'lockstep_heartbeat_timeout_s':
                self._hb_timeout = float(value)
            elif name == 'deadman_timeout_s':
                self._deadman_s = float(value)
            elif name == 'lockstep_heartbeat_lag_steps':
                self._hb_lag_steps = int(value)
            elif name == 'command_timeout_s':
                self._command_timeout_s = float(value)
            elif name == 'hold_at_step':
                self._set_hold(int(value))
        if self.lockstep and not new.keys().isdisjoint(
                ('lockstep_timeout_s', 'lockstep_heartbeat_timeout_s')):
            # checks four times per the shorter timeout, as at start
            self._timer.timer_period_ns = int(self._lockstep_tick_s() * 1e9)

    def _lockstep_tick_s(self) -> float:
        """How often the lockstep timer checks for a late command or heartbeat: four times per
        the shorter timeout."""
        return min(min(self._lockstep_timeout, self._hb_timeout) / 4.0, _LOCKSTEP_TICK_S)

    # -- dead-man --
    def _deadman_steps(self) -> int:
        return max(1, int(round(self._deadman_s / SAMPLE_PERIOD_S)))

    def _heartbeat_alive(self) -> tuple[bool, str]:
        k = self.plant.k
        if self._hb_step < 0:
            return False, 'no safety heartbeat received (is the safety node running?)'
        if self.lockstep:
            lag = k - self._hb_step
            if lag > self._deadman_steps():
                return False, (f'safety heartbeat stale: newest is for step {self._hb_step}, '
                               f'plant is at step {k}')
        else:
            age = (k - self._hb_rx_step) * SAMPLE_PERIOD_S
            if age > self._deadman_s:
                return False, f'safety heartbeat stale: {age:.3f} s old'
        return True, ''

    def _vent(self, reason: str) -> None:
        if not self.plant.vented:
            self.plant.vented = True
            self.get_logger().warn(f'VENTED at step {self.plant.k}: {reason}')

    # -- callbacks --
    def _on_heartbeat(self, msg: Heartbeat) -> None:
        if self._vent_count.on_heartbeat(int(msg.vents), stamp_ns(msg.header.stamp)):
            # A vent command the safety node sent (its /pam/vent may come later or not at all).
            self._vent(f'safety heartbeat: vent command #{msg.vents} (ahead of its message)')
        step = int(msg.step)
        if step > self._hb_step:
            self._hb_step = step
        self._hb_rx_step = self.plant.k
        self._hb_rx_wall = time.monotonic()
        if self._pending:
            self._try_advance()

    def _on_vent(self, msg: VentCommand) -> None:
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.vent, msg.reason)
        if key == self._last_vent_key:
            return
        self._last_vent_key = key
        if msg.vent:
            reason = f'vent command: {msg.reason or "(no reason given)"}'
            if not self._vent_count.on_command(int(msg.number), stamp_ns(msg.header.stamp)):
                # Applied already from the heartbeat that counted it; arriving after a reset
                # that came in between, it is no new vent.
                self.get_logger().info(f'{reason} (#{msg.number}) at step {self.plant.k}: '
                                       'applied from the heartbeat already')
                return
            if self.plant.vented:
                # Usually the heartbeat's count got here first: the operator still reads why.
                self.get_logger().info(f'{reason} at step {self.plant.k} (already vented)')
            self._vent(reason)
            if self._pending:          # a vented plant does not wait for the heartbeat
                self._try_advance()

    def _on_reset_vent(self, request: Trigger.Request, response: Trigger.Response):
        alive, why = self._heartbeat_alive()
        if not self.active:
            alive, why = False, f'the plant is {self.lifecycle_state}, not active'
        elif alive:
            problems = self._writers.problems()
            if problems:
                alive, why = False, '; '.join(problems)
        if not alive:
            response.success = False
            response.message = f'reset refused: {why}'
            return response
        was = self.plant.vented
        self.plant.vented = False
        response.success = True
        response.message = (f'relief valves closed at step {self.plant.k}: armed'
                            if was else 'already armed')
        if was:
            self.get_logger().info(response.message)
        return response

    def _on_valves(self, msg: ValveCommands) -> None:
        if self.lockstep:
            if int(msg.step) != self.plant.k or self._pending:
                self.stats['stale_commands'] += 1
                return
            self._take(msg)
            self._commands_flowing = True
            self._pending = True
            self._try_advance()
        else:
            step = int(msg.step)
            if step < self._cmd_step:
                self.stats['stale_commands'] += 1      # older than one already applied
                return
            if step < self.plant.k and self._cmd_step >= 0:
                self.deadlines['late'] += 1            # its sample's deadline has passed
            self._take(msg)
            self._cmd_step = step
            self._command_wall = time.monotonic()

    def _take(self, msg: ValveCommands) -> None:
        np.copyto(self._va, msg.valve_a)
        np.copyto(self._vb, msg.valve_b)
        if not (np.isfinite(self._va).all() and np.isfinite(self._vb).all()):
            # Bad input loses nothing: those valves stay closed, the step still runs.
            self.stats['bad_commands'] += 1
            np.nan_to_num(self._va, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            np.nan_to_num(self._vb, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
            self.get_logger().warn('non-finite valve command: those valves held closed',
                                   throttle_duration_sec=_WARN_PERIOD_S)

    def _awaits_heartbeat(self) -> bool:
        if self.plant.k - self._hb_step <= self._hb_lag_steps:
            return False
        if not self.plant.vented:
            return True       # the lockstep timer vents if it does not come in time
        # Vented: keep a live safety node in step (it arms from what it has processed).
        return time.monotonic() - self._hb_rx_wall < self._hb_timeout

    def _held(self) -> bool:
        return 0 <= self._hold_at <= self.plant.k

    def _set_hold(self, step: int) -> None:
        was = self._held()
        if was and step == self._hold_at == self.plant.k and self._commands_flowing:
            # Set again to the step it is held at: a client that lost that step's samples asks
            # for them again (its participant was out of the graph for a moment, past its DDS
            # lease: nothing volatile published meanwhile is ever sent to it). The loop
            # answers a re-published sample unchanged, as at start-up; nothing steps.
            self.stats['republished'] += 1
            self._publish()
            return
        self._hold_at = step
        if was and not self._held():
            # The time spent held is nobody's lateness: the wall-clock bounds restart now.
            now = time.monotonic()
            self._published_wall = now
            if self._hb_rx_wall > -math.inf:
                self._hb_rx_wall = now
            if self._pending:
                # Stepped from the executor's next round, not inside this parameter callback:
                # a request that reached the plant before the release (the safety node's
                # /plant/reset_vent when it arms) is handled first, whatever the executor's
                # order of the two services.
                self._release.trigger()

    def _on_release(self) -> None:
        if self._pending:
            self._try_advance()

    def _try_advance(self) -> None:
        """Lockstep: step with the pending command unless the plant awaits the heartbeat or is
        held."""
        if self._held() or self._awaits_heartbeat():
            return
        self._step_pending()

    def _pend_closed_valves(self, missed: bool) -> None:
        """Lockstep: step k is to be taken with the valves closed, like a command (after the
        safety heartbeat); ``missed``: it counts as a missed cycle."""
        self._va[:] = 0.0
        self._vb[:] = 0.0
        self._missed = missed
        self._pending = True

    def _step_pending(self) -> None:
        self._pending = False
        self._count_lockstep_cycle(answered=not self._missed)
        self._missed = False
        self._advance(self._va, self._vb)

    def _count_lockstep_cycle(self, answered: bool) -> None:
        # Lockstep: the plant waits for every command, so a cycle is missed only when the
        # controller stays silent for lockstep_timeout_s (dead or stopped) and the plant steps
        # with the valves closed; the run is counted as in realtime.
        d = self.deadlines
        d['cycles'] += 1
        if answered:
            d['run'] = 0
            return
        d['missed'] += 1
        d['run'] += 1
        if d['run'] > d['longest_run']:
            d['longest_run'] = d['run']

    def _advance(self, va: np.ndarray, vb: np.ndarray) -> None:
        self.plant.step(va, vb)
        self._publish()
        if self._emg_pub is not None:
            # Once per step taken (never with a re-published sample): the block of that step.
            fill_emg(self.plant.out, self._emg_msg)
            try:
                self._emg_pub.publish(self._emg_msg)
            except Exception:
                if self.context.ok():
                    raise

    def _on_lockstep_timer(self) -> None:
        if self._held() and self._commands_flowing:
            return                       # held: no timeout runs (the loop already closed)
        if self._pending and not self._awaits_heartbeat():
            self._try_advance()          # no controller, no heartbeat to wait for
            return
        waited = time.monotonic() - self._published_wall
        if not self._commands_flowing:   # (so nothing is pending either)
            if waited >= min(self._lockstep_timeout, _REPUBLISH_PERIOD_S):
                self.stats['republished'] += 1
                self._publish()
            return
        if self._pending:
            # The step (its command here, or a missed cycle) waits for the safety heartbeat for
            # its own timeout: a controller timeout shortened to count a stopped controller's
            # missed cycles quickly must not make the dead-man vent whenever the safety node
            # loses the CPU that long (vented, the plant stepped on without it, and the starved
            # node's depth-10 reader lost the sample whose run reached the limit).
            if waited < self._hb_timeout:
                return
            if not self.plant.vented:
                self.stats['deadman_vents'] += 1
                self._vent(f'dead-man: no safety heartbeat for step >= '
                           f'{self.plant.k - self._hb_lag_steps} within {self._hb_timeout} s')
            self._step_pending()
        elif waited >= self._lockstep_timeout:
            self.stats['missed_commands'] += 1
            self.get_logger().warn(
                f'no valve command for step {self.plant.k} within {self._lockstep_timeout} s: '
                f'stepping with valves closed ({self.stats["missed_commands"]} so far)',
                throttle_duration_sec=_WARN_PERIOD_S)
            # Step k is a missed cycle, taken like a command: once the safety node has judged
            # sample k (its heartbeat), so it sees every sample of the run however slow it is
            # (stepping on without it, a starved safety node's depth-10 reader dropped the
            # run's first sample and dated the vent one step late). A command for k that comes
            # now is stale; the dead-man wait starts now.
            self._pend_closed_valves(missed=True)
            self._published_wall = time.monotonic()
            self._try_advance()

    def _on_realtime_timer(self) -> None:
        # Sample k belongs to wall time t0 + k dt: a late tick catches up (every sample is
        # still published); far behind (a stalled machine), the schedule restarts from now.
        due = int((time.monotonic() - self._rt_t0) / SAMPLE_PERIOD_S) - self._rt_k0
        behind = due - self.plant.k
        if behind > _REALTIME_MAX_CATCH_UP:
            self.stats['overruns'] += 1
            self.get_logger().warn(f'realtime: {behind} steps behind the wall clock; skipping '
                                   'ahead', throttle_duration_sec=_WARN_PERIOD_S)
            self._rt_k0 += behind - 1
            behind = 1
        fresh = time.monotonic() - self._command_wall <= self._command_timeout_s
        if not fresh and behind > 0:
            self.stats['stale_command_steps'] += behind
        d = self.deadlines
        for _ in range(behind):
            # Sample plant.k's deadline is now: was its command here (module docstring)? The
            # run is how many of the newest samples are unanswered (a loop one cycle late
            # throughout misses every deadline, but its run stays 1).
            d['cycles'] += 1
            run = self.plant.k - self._cmd_step if self._cmd_step >= 0 else 0
            d['run'] = run
            if run:
                d['missed'] += 1
                if run > d['longest_run']:
                    d['longest_run'] = run
            if not self.plant.vented and self._hb_step >= 0 and \
                    (self.plant.k - self._hb_rx_step) * SAMPLE_PERIOD_S > self._deadman_s:
                self.stats['deadman_vents'] += 1
                self._vent(f'dead-man: safety heartbeat older than {self._deadman_s} s')
            if fresh:
                self._advance(self._va, self._vb)
            else:
                self._advance(self._closed, self._closed)

    # -- publishing --
    def _publish(self) -> None:
        out = self.plant.out
        k = out.step
        if self.lockstep:
            stamp = set_stamp_ns(self._clock_msg.clock, step_ns(k))
        else:
            # Realtime: the sample's nominal wall time on the 500 Hz schedule (ROS time).
            stamp = set_stamp_ns(self._rt_stamp, self._rt_stamp0_ns + step_ns(k + self._rt_k0))
        cyl, fs, gt = self._cyl_msg, self._fs_msg, self._gt_msg
        fill_samples(out, stamp, self.deadlines['run'], cyl, fs, gt)
        try:
            if self._clock_pub is not None:
                self._clock_pub.publish(self._clock_msg)
            self._cyl_pub.publish(cyl)
            self._fs_pub.publish(fs)
            self._gt_pub.publish(gt)
        except Exception:
            if self.context.ok():
                raise
            return          # shutting down (SIGINT mid-step): nothing left to publish to
        self._published_wall = time.monotonic()
        if self.lockstep and self._commands_flowing and \
                self._valve_sub.get_publisher_count() == 0:
            # The controller is gone (no writer left, its lease expired): no command can come.
            # Step on with closed valves, paced by the safety heartbeat as a command would be,
            # rather than lockstep_timeout_s of wall time per step.
            self._pend_closed_valves(missed=False)
            self.stats['no_controller_steps'] += 1

    # -- one writer per command stream --
    def _check_writers(self) -> None:
        problems = self._writers.problems()
        if problems and not self.plant.vented:
            self.stats['writer_vents'] += 1
            self._vent('; '.join(problems))

    def _publish_diagnostics(self) -> None:
        """The deadline counts (lockstep: only the cycles a silent controller left unanswered
        for ``lockstep_timeout_s``, the plant waits for every command otherwise)."""
        d = self.deadlines
        status = self._diag_msg.status[0]
        status.level = DiagnosticStatus.OK
        if self.lockstep:
            status.message = (f'lockstep: {d["missed"]} of {d["cycles"]} cycles stepped without '
                              'their command (the controller silent for lockstep_timeout_s)')
            if d['run']:
                status.level = DiagnosticStatus.WARN
        elif self._cmd_step < 0:
            status.message = 'no valve command yet: stepping with the valves closed'
        else:
            status.message = f'{d["missed"]} of {d["cycles"]} cycles without their command'
            if d['run']:
                status.level = DiagnosticStatus.WARN
        status.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('cycles', d['cycles']), ('missed_cycles', d['missed']),
            ('late_commands', d['late']), ('never_answered', d['missed'] - d['late']),
            ('consecutive_missed', d['run']), ('longest_missed_run', d['longest_run']),
            ('lockstep_missed_commands', self.stats['missed_commands']))]
        if self.lockstep:
            # Where a stopped loop waits, for the operator's `ros2 topic echo /diagnostics` and
            # the protocol driver's error when the loop does not move.
            status.values += [KeyValue(key=k, value=str(v)) for k, v in (
                ('step', self.plant.k), ('hold_at_step', self._hold_at),
                ('newest_heartbeat_step', self._hb_step), ('waits_for', self._lockstep_waits()))]
        self._diag_msg.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(self._diag_msg)

    def _lockstep_waits(self) -> str:
        """What the lockstep loop waits for before the plant takes its next step."""
        k = self.plant.k
        if not self._commands_flowing:
            return (f'the first valve command (step {k} re-published every '
                    f'{_REPUBLISH_PERIOD_S:g} s)')
        if self._held():
            return f'a release (held at step {self._hold_at})'
        if not self._pending:
            return f'the valve command for step {k}'
        if self._awaits_heartbeat():
            return f'the safety heartbeat for step >= {k - self._hb_lag_steps}'
        return 'nothing (stepping)'

    def _stats_line(self) -> str:
        s = self.stats
        d = self.deadlines
        deadlines = '' if self.lockstep else (
            f'; deadlines: {d["missed"]} of {d["cycles"]} cycles missed ({d["late"]} late, '
            f'{d["missed"] - d["late"]} never answered, longest run {d["longest_run"]})')
        return (f'stopped at step {self.plant.k}: {s["missed_commands"]} missed, '
                f'{s["stale_commands"]} stale, {s["bad_commands"]} non-finite commands, '
                f'{s["republished"]} re-publishes, {s["deadman_vents"]} dead-man vents, '
                f'{s["writer_vents"]} second-writer vents, {s["stale_command_steps"]} steps '
                f'with a stale command (realtime), {s["no_controller_steps"]} steps without a '
                f'controller{deadlines}')

    @staticmethod
    def _log_stderr(text: str) -> None:
        # print, not the node logger: after SIGINT the context (and /rosout) is already gone.
        print(f'[plant] {text}', file=sys.stderr, flush=True)


def main() -> int:
    return run_node(PlantNode)


if __name__ == '__main__':
    raise SystemExit(main())
