"""The workcell in one process, without DDS: plant, kinematics, safety monitors, replay and
controller stepped in one loop, in the lockstep graph's order (docs/ARCHITECTURE.md, "Time").

Every node's logic is the node's own, from the core (and the plant from ``pam_pogo_sim``):
:func:`~pam_pogo_sim.physics.plant_from_params`,
:func:`~pam_pogo_core.kinematics.estimator_from_params`,
:func:`~pam_pogo_core.safety.supervisor_config`,
:func:`~pam_pogo_core.replay.manager_from_params` and
:func:`~pam_pogo_core.control.controller_from_params`, built from the same parameter files the
graph's nodes start with, and the messages are filled by the nodes' own functions. Only the
transport is replaced: a sample is handed to the next node by a function call instead of a
topic, and a driver's change (a mode, a plant parameter, arming, venting) is made between the
controller's answer to the held step and the plant's next step, which is where the lockstep
graph's ``pam-pogo protocol`` makes it (the plant held at that step, every node's answer out).
So the same subject, seed and conditions give the same samples as the graph, bit for bit
(``test/test_protocol_determinism.py``: the graph on a loaded machine;
``test/test_inprocess.py``: the composed graph).

Per plant step k, as in the graph: the plant's sample k; the kinematic state k; the safety
monitors on the sample (and the stream ages); the replay manager's gait phase of k and
reference of k + 1; the safety monitors on the kinematic state and the gait phase; the
controller's answer to k with the reference of k (computed one step earlier), used only while
armed; the monitors on the controller status; then the plant steps with that command.

A session (:func:`run_protocol_inprocess`) records the graph recorder's format: one rosbag2 MCAP
bag with the loop's topics (CDR, the nodes' message types and offered QoS), the latched state in
force at the start, and the session metadata (:class:`pam_pogo_core.session_log.SessionLog`).
Not in it: what only the transport has (``/rosout``, ``/diagnostics``, parameter and lifecycle
events).
"""
from __future__ import annotations

import datetime
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pam_pogo_msgs.msg import (ControllerStatus, CylinderStates, Footswitches, GaitPhase,
                               GroundTruth, Heartbeat, KinematicState, ReferenceState,
                               SafetyStatus, SessionEvent, ValveCommands, VentCommand)
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from pam_pogo_common import qos
from pam_pogo_common.params import check_values
from pam_pogo_control.controller_node import fill_answer
from pam_pogo_control.controller_node import parameter_rules as controller_rules
from pam_pogo_control.controller_node import reference_rule_problem
from pam_pogo_control.kinematics_node import PARAMETER_RULES as KINEMATICS_RULES
from pam_pogo_control.kinematics_node import fill_kinematic_state
from pam_pogo_control.protocol import (SAMPLE_HOLD_STEPS, ModeRefused, ProtocolError,
                                       ProtocolOptions, ProtocolScript, SafetyVented,
                                       SessionDriver, prepare_session, session_graph,
                                       write_protocol_json)
from pam_pogo_control.recorder_node import git_revision, qos_from_rclpy
from pam_pogo_control.replay_node import PARAMETER_RULES as REPLAY_RULES
from pam_pogo_control.replay_node import (assist_message, fill_phase_and_reference, mean_message,
                                          mode_message)
from pam_pogo_core import bag
from pam_pogo_core import topics as names
from pam_pogo_core.control import Reference, ReferenceSelector, controller_from_params
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.geometry import N_CYL, load_geometry
from pam_pogo_core.kinematics import estimator_from_params
from pam_pogo_core.modes import MODE_SAFE
from pam_pogo_core.replay import ModeRequest, assist_settings, manager_from_params, teach_config
from pam_pogo_core.safety import SafetyState, SafetySupervisor, supervisor_config
from pam_pogo_core.session_log import SessionLog, metadata_values
from pam_pogo_core.timing import (SAMPLE_PERIOD_S, ns_as_stamp_s, set_stamp_ns, stamp_ns, stamp_s,
                                  step_ns, steps_in)
from pam_pogo_safety.safety_node import fill_vent, status_message
from pam_pogo_sim.physics import apply_world_parameters, plant_from_params
from pam_pogo_sim.plant_node import emg_message, fill_emg, fill_samples
from pam_pogo_sim.plant_node import combination_problem as plant_combination_problem
from pam_pogo_sim.plant_node import parameter_rules as plant_rules


class InProcessRecorder:
    """Writes what the loop produces into a session bag, as the recorder node would."""

    # topic -> (message type, the publisher's QoS profile name in pam_pogo_common.qos)
    TOPICS = {
        names.CLOCK: ('rosgraph_msgs/msg/Clock', 'LOOP_WRITER'),
        names.CYLINDER_STATES: ('pam_pogo_msgs/msg/CylinderStates', 'LOOP_WRITER'),
        names.FOOTSWITCHES: ('pam_pogo_msgs/msg/Footswitches', 'LOOP_WRITER'),
        names.EMG: ('pam_pogo_msgs/msg/EmgBlock', 'LOOP_WRITER'),
        names.GROUND_TRUTH: ('pam_pogo_msgs/msg/GroundTruth', 'LOOP_WRITER'),
        names.KINEMATIC_STATE: ('pam_pogo_msgs/msg/KinematicState', 'LOOP_WRITER'),
        names.SAFETY_HEARTBEAT: ('pam_pogo_msgs/msg/Heartbeat', 'LOOP_WRITER'),
        names.REFERENCE: ('pam_pogo_msgs/msg/ReferenceState', 'LOOP_WRITER'),
        names.GAIT_PHASE: ('pam_pogo_msgs/msg/GaitPhase', 'LOOP_WRITER'),
        names.VALVE_COMMANDS: ('pam_pogo_msgs/msg/ValveCommands', 'LOOP_WRITER'),
        names.CONTROLLER_STATUS: ('pam_pogo_msgs/msg/ControllerStatus', 'LOOP_WRITER'),
        names.MODE: ('pam_pogo_msgs/msg/ModeState', 'LATCHED'),
        names.MEAN_TRAJECTORY: ('pam_pogo_msgs/msg/MeanTrajectory', 'LATCHED'),
        names.SAFETY_STATUS: ('pam_pogo_msgs/msg/SafetyStatus', 'LATCHED'),
        names.VENT: ('pam_pogo_msgs/msg/VentCommand', 'LATCHED'),
        names.SESSION_EVENTS: ('pam_pogo_msgs/msg/SessionEvent', 'SESSION_EVENTS'),
        names.ASSIST: ('pam_pogo_msgs/msg/AssistState', 'EVENTS'),
    }

    #: What the analysis reads (``pam-pogo analyze``), the latched state and the session events:
    #: a sweep's cells record only these (the full set costs about twice the loop's CPU).
    ANALYSIS_TOPICS = (names.CYLINDER_STATES, names.FOOTSWITCHES, names.EMG,
                       names.GROUND_TRUTH, names.KINEMATIC_STATE, names.REFERENCE,
                       names.GAIT_PHASE, names.MODE, names.ASSIST,
                       names.MEAN_TRAJECTORY, names.SAFETY_STATUS, names.VENT, names.SESSION_EVENTS)

    def __init__(self, topics: tuple[str, ...] | None = None) -> None:
        unknown = set(topics or ()) - set(self.TOPICS)
        if unknown:
            raise ValueError(f'inprocess recorder: unknown topics {sorted(unknown)}')
        self.topics = tuple(topics) if topics else tuple(self.TOPICS)
        self._serialize = serialize_message
        self.writer = None
        self.log = None
        self.counts: dict[str, int] = {}
        self._latched: dict[str, tuple[Any, int]] = {}

    def start(self, path: Path, now_ns: int, *, subject: str, notes: str,
              parameters: dict[str, Any], recorder_params: dict[str, Any]) -> None:
        if path.exists():
            raise ProtocolError(f'{path} exists already; a session bag is never overwritten')
        started = time.time()
        custom = {
            'subject': subject, 'notes': notes,
            'git_revision': git_revision(recorder_params.get('source_dir') or None),
            'session_start_unix_s': f'{started:.3f}',
            'session_start': datetime.datetime.fromtimestamp(started).astimezone().isoformat(),
            'time_source': 'sim', 'ros_domain_id': '', 'recorder': 'inprocess',
            'engine': 'inprocess',
            'parameters': json.dumps(parameters, sort_keys=True),
            'events': '[]', 'conditions': '[]', 'mode_changes': '[]',
        }
        split = float(recorder_params.get('split_duration_s', 60.0))
        self.writer = bag.BagWriter(
            path, custom_data=custom, split_duration_s=split or None,
            flush_period_s=float(recorder_params.get('flush_period_s', 1.0)),
            compression=recorder_params.get('compression', 'none')).open()
        library = bag.InterfaceLibrary.from_environment()
        for topic, (type_name, profile) in self.TOPICS.items():
            if topic not in self.topics:
                continue
            self.writer.add_topic(library.topic(topic, type_name,
                                                [qos_from_rclpy(getattr(qos, profile))]))
        self.log = SessionLog()
        self.counts = {topic: 0 for topic in self.topics}
        # The state in force when the session starts, logged at the start (as the recorder).
        for topic, (msg, _) in sorted(self._latched.items(), key=lambda kv: kv[1][1]):
            self._write(topic, msg, now_ns)

    def record(self, topic: str, msg: Any, log_ns: int) -> None:
        if topic not in self.topics:
            return
        if self.TOPICS[topic][1] == 'LATCHED':
            self._latched[topic] = (msg, log_ns)
        if self.writer is not None:
            self._write(topic, msg, log_ns)

    def _write(self, topic: str, msg: Any, log_ns: int) -> None:
        self.writer.write(topic, self._serialize(msg), log_ns)
        self.counts[topic] += 1
        if topic == names.SESSION_EVENTS:
            stamp = stamp_ns(msg.header.stamp)
            self.writer.update_custom_data(
                self.log.event(stamp, log_ns, msg.kind, msg.label, msg.detail))
        elif topic == names.MODE:
            stamp = stamp_ns(msg.header.stamp)
            values = self.log.mode(stamp, log_ns, mode=msg.mode, sync=msg.sync,
                                   estimator=msg.estimator, pogo=msg.pogo,
                                   amplitude_scale=msg.amplitude_scale, offset=msg.offset,
                                   message=msg.message)
            if values:
                self.writer.update_custom_data(values)

    def stop(self, parameters: dict[str, Any]) -> str:
        writer, self.writer = self.writer, None
        if writer is None:
            return 'no session is running'
        writer.close(custom_data=metadata_values(
            received_counts=self.counts, missed_counts={},   # nothing is lost in one loop
            session_end_unix_s=f'{time.time():.3f}',
            parameters=parameters))
        return f'stopped; {writer.path}: {sum(writer.counts.values())} messages'


def check_parameters(params: dict[str, dict[str, Any]]) -> None:
    """Refuse, as each node refuses at start-up, parameter values outside the nodes' rules
    (ProtocolError naming the node and the parameter; the safety node's are the supervisor's
    own check, :func:`~pam_pogo_core.safety.supervisor_config`)."""
    plant, controller = params['plant'], params['controller']
    try:
        check_values('plant', plant, plant_rules(plant.get('geometry_file', 'geometry.yaml')))
        check_values('kinematics', params['kinematics'], KINEMATICS_RULES)
        check_values('replay', params['replay'], REPLAY_RULES)
        check_values('controller', controller, controller_rules(
            load_geometry(controller.get('geometry_file', 'geometry.yaml'))))
        # The start-up cross-checks of the nodes (in process is lockstep: no realtime wait cap).
        if 'reference_wait_s' in controller and 'reference_timeout_s' in controller:
            why = reference_rule_problem(float(controller['reference_wait_s']),
                                         float(controller['reference_timeout_s']), False)
            if why:
                raise ValueError(f'controller: {why}')
        why = plant_combination_problem(plant)
        if why:
            raise ValueError(f'plant: {why}')
        try:
            teach_config(params['replay'])
        except KeyError:
            pass                            # not all given: the manager's defaults apply
        except ValueError as exc:
            raise ValueError(f'replay: teach parameters: {exc}') from exc
        try:
            assist_settings(params['replay'])
        except KeyError:
            pass
        except ConfigError as exc:
            raise ValueError(f'replay: {exc}') from exc
        safety = params['safety']
        supervisor_config(safety, load_geometry(safety.get('geometry_file', 'geometry.yaml')))
    except (ValueError, ConfigError) as exc:
        raise ProtocolError(str(exc)) from exc


class InProcessWorkcell:
    """The six nodes' logic in one loop (module docstring). ``params``: node name -> the
    parameter values the graph's node would start with (``NodeSpec.parameter_values``)."""

    def __init__(self, params: dict[str, dict[str, Any]],
                 recorder: InProcessRecorder | None = None) -> None:
        check_parameters(params)
        self.params = params
        self.recorder = recorder
        self.plant = plant_from_params(params['plant'])
        self.kinematics = estimator_from_params(
            load_geometry(params['kinematics']['geometry_file']), params['kinematics'])
        self.safety = SafetySupervisor(supervisor_config(
            params['safety'], load_geometry(params['safety']['geometry_file'])))
        self.replay = manager_from_params(load_geometry(), params['replay'],
                                          on_mean=self._on_mean, on_assist=self._on_assist)
        self.controller = controller_from_params(
            load_geometry(params['controller']['geometry_file']), params['controller'])
        self.controller_armed = False      # the controller's view of /safety/status
        # The controller node's rule for which reference answers state k (times: sim time;
        # in process a reference is never late).
        cp = params['controller']
        self.selector = ReferenceSelector(wait_s=float(cp['reference_wait_s']),
                                          active_window_s=float(cp['reference_timeout_s']))
        self._answered = -1                # the newest step every node has answered
        self._va = np.zeros(N_CYL)         # the command the plant steps with (valves closed)
        self._vb = np.zeros(N_CYL)
        self._vents = 0
        self._last_vent_ns = -1
        self._safety_version = -1
        self.tripped = None                # the fault that vented an armed workcell
        self._m = {'clock': Clock(), 'cyl': CylinderStates(), 'fs': Footswitches(),
                   'gt': GroundTruth(), 'kin': KinematicState(), 'hb': Heartbeat(),
                   'ref': ReferenceState(), 'phase': GaitPhase(), 'valves': ValveCommands(),
                   'status': ControllerStatus(),
                   'emg': emg_message(self.plant.emg.s.sample_rate_hz)
                   if self.plant.emg is not None else None}
        self._m['kin'].header.frame_id = 'pam_base'
        self._m['ref'].header.frame_id = 'pam_base'
        self._m['hb'].node = '/safety'
        # As at the graph's activation: the safety node vents (start-up) and says so; the
        # replay node and the controller follow that status.
        self._vent(True, self.safety.vent_reason or 'start-up')
        self._publish_safety()

    # -- time --
    @property
    def step(self) -> int:
        return self.plant.k

    @property
    def ground_truth(self) -> GroundTruth:
        """The newest ground truth sample (the plant's sample of the step it is held at)."""
        return self._m['gt']

    @property
    def now_s(self) -> float:
        """Sim time [s] as the graph's clients read the plant's /clock (sec + 1e-9 nanosec)."""
        return ns_as_stamp_s(step_ns(self.plant.k))

    def _log_ns(self) -> int:
        return step_ns(self.plant.k)

    def _record(self, topic: str, msg: Any) -> None:
        if self.recorder is not None:
            self.recorder.record(topic, msg, self._log_ns())

    # -- the loop --
    def advance_to(self, held: int) -> None:
        """Step until the plant is held at ``held``: sample ``held`` answered by every node,
        the plant not yet stepped past it."""
        while True:
            if self._answered < self.plant.k:
                self._cycle()
            if self.plant.k >= held:
                return
            self.plant.step(self._va, self._vb)

    def _cycle(self) -> None:
        m = self._m
        out = self.plant.out
        k = out.step
        stamp = set_stamp_ns(m['clock'].clock, step_ns(k))
        t = stamp_s(stamp)
        # The plant's sample k.
        fill_samples(out, stamp, 0, m['cyl'], m['fs'], m['gt'])
        self._record(names.CLOCK, m['clock'])
        self._record(names.CYLINDER_STATES, m['cyl'])
        self._record(names.FOOTSWITCHES, m['fs'])
        self._record(names.GROUND_TRUTH, m['gt'])
        if out.emg is not None and out.emg_step >= 0 and out.emg_step == k - 1:
            # The block of the step that made sample k, as the plant node publishes it after
            # taking a step (a sample is answered once: advance_to's _answered guard).
            fill_emg(out, m['emg'])
            self._record(names.EMG, m['emg'])
        cyl = m['cyl']
        # Kinematics.
        est = self.kinematics.update(k, cyl.length_m, cyl.pressure_a_pa, cyl.pressure_b_pa,
                                     cyl.supply_pressure_pa, cyl.vented)
        kin = fill_kinematic_state(est, stamp, m['kin'])
        self._record(names.KINEMATIC_STATE, kin)
        # Safety on the sample, then its heartbeat; the stream ages on the clock tick.
        sup = self.safety
        if sup.on_cylinder_states(t, cyl.length_m, cyl.pressure_a_pa, cyl.pressure_b_pa,
                                  cyl.supply_pressure_pa, cyl.vented, t, cyl.missed_cycles):
            self._trip()
        hb = m['hb']
        hb.header.stamp = stamp
        hb.step = k
        hb.vents = self._vents
        self._record(names.SAFETY_HEARTBEAT, hb)
        if sup.check_watchdogs(t):
            self._trip()
        # Replay: footswitches up to k, the gait phase of k, the reference of k + 1. The
        # messages' arrays are the node's own copies, as a subscriber's are.
        rp = self.replay
        rp.add_footswitch(k, t, bool(m['fs'].right))
        overflowed = rp.teach_overflowed
        rp.step(k, t, kin.position.copy(), kin.velocity.copy(), bool(kin.valid))
        if rp.teach_overflowed and not overflowed:
            print('inprocess: teach buffer full: later samples are not recorded',
                  file=sys.stderr)
        o = rp.out
        ph, ref = m['phase'], m['ref']
        fill_phase_and_reference(o, stamp, k, ph, ref)
        self._record(names.REFERENCE, ref)
        self._record(names.GAIT_PHASE, ph)
        if sup.on_kinematic_state(t, kin.position, kin.velocity, kin.redundancy_residual_m,
                                  kin.valid, t):
            self._trip()
        values = (ph.t_est, ph.t_rep, ph.error, ph.speed) if ph.replaying else ()
        if sup.on_gait_phase(t, values, t):
            self._trip()
        # Controller: step k's reference (the replay's answer to k - 1), only while armed.
        reference = None
        if kin.valid:
            reference = self.selector.choose(k, t, True, self.controller_armed)[1]
        c = self.controller.step_state(kin, armed=self.controller_armed, reference=reference)
        fill_answer(c, stamp, k, m['valves'], m['status'])
        self._record(names.VALVE_COMMANDS, m['valves'])
        self._record(names.CONTROLLER_STATUS, m['status'])
        # As the plant takes a command: a non-finite valve stays closed.
        np.copyto(self._va, m['valves'].valve_a)
        np.copyto(self._vb, m['valves'].valve_b)
        np.nan_to_num(self._va, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        np.nan_to_num(self._vb, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        if sup.on_controller_status(t, m['status'].mode != MODE_SAFE, m['status'].force_error_n, t):
            self._trip()
        # The reference for k + 1 as the controller receives it (a copy, as a message is).
        self.selector.add(k + 1, Reference(k + 1, bool(o.pam_active), bool(o.pogo_active),
                                           np.array(o.position, dtype=float),
                                           np.array(o.velocity, dtype=float),
                                           np.array(o.gain_scale_p, dtype=float),
                                           np.array(o.gain_scale_d, dtype=float)), t)
        self._answered = k
        if sup.version != self._safety_version:
            self._publish_safety()

    # -- safety --
    def _trip(self) -> None:
        """A monitor vented an armed workcell: the plant vents before its next step."""
        fault = self.safety.latched
        self.tripped = fault
        self._vent(True, fault.name if fault else self.safety.vent_reason)
        self._publish_safety()

    def _vent(self, vent: bool, reason: str) -> None:
        t = self.safety.now_s if math.isfinite(self.safety.now_s) else 0.0
        if vent:
            self._vents += 1
            self.plant.vented = True
        msg = VentCommand()
        self._last_vent_ns = fill_vent(msg, vent, reason, t, self._last_vent_ns, self._vents)
        self._record(names.VENT, msg)

    def _publish_safety(self) -> None:
        msg = status_message(self.safety)
        self._safety_version = self.safety.version
        self._record(names.SAFETY_STATUS, msg)
        armed = msg.state == SafetyStatus.STATE_ARMED
        # The controller: a fresh valve model and force-rate filter when it arms.
        if armed and not self.controller_armed:
            self.controller.reset()
        self.controller_armed = armed
        if self.replay.on_safety(armed, msg.fault_name or msg.message):
            self._publish_mode()

    def _publish_mode(self) -> None:
        m = mode_message(self.replay)
        set_stamp_ns(m.header.stamp, step_ns(self.plant.k))
        self._record(names.MODE, m)

    def _on_assist(self, st: Any) -> None:
        self._record(names.ASSIST, assist_message(st))

    def _on_mean(self, mean: Any) -> None:
        m = mean_message(mean)
        set_stamp_ns(m.header.stamp, step_ns(self.plant.k))
        self._record(names.MEAN_TRAJECTORY, m)

    # -- the services --
    def reset(self) -> tuple[bool, str]:
        """/safety/reset: arm (refused with the reasons while a fault holds)."""
        sup = self.safety
        was_armed = sup.state is SafetyState.ARMED
        now = max(self.now_s, sup.now_s)
        ok, message = sup.try_reset(now, now)
        if ok and not was_armed:
            self._vent(False, 'reset')
            self.plant.vented = False           # /plant/reset_vent (the heartbeat is alive)
            sup.plant_reset_done(True, '', sup.now_s)
            self._publish_safety()
        return ok, message

    def manual_vent(self, switch: str) -> None:
        now = max(self.now_s, self.safety.now_s)
        self.safety.manual_vent(switch, now)
        self._vent(True, switch)
        self._publish_safety()

    def set_mode(self, req: Any) -> tuple[bool, str]:
        ok, message = self.replay.set_mode(req)
        if ok:
            self._publish_mode()
        return ok, message

    def set_plant(self, values: dict[str, Any]) -> None:
        if values.get('pogo_attached', self.plant.settings.pogo_attached) and \
                not values.get('robot_attached', self.plant.settings.robot_attached):
            raise ProtocolError('plant parameter pogo_attached refused: pogo_attached needs '
                                'robot_attached')
        apply_world_parameters(self.plant, values)


class InProcessDriver(ProtocolScript):
    """The protocol's primitives on an :class:`InProcessWorkcell` (the same script as the
    graph's :class:`~pam_pogo_control.protocol.SessionDriver`)."""

    def __init__(self, workcell: InProcessWorkcell, opts: ProtocolOptions,
                 progress: bool = True) -> None:
        self.cell = workcell
        self.opts = opts
        self.armed = False
        self.held_step = SessionDriver.FIRST_HOLD
        self.step_s = SAMPLE_PERIOD_S
        self.progress = progress
        self.cell.advance_to(self.held_step)

    @property
    def now(self) -> float:
        return self.cell.now_s

    def check_graph(self) -> None:
        pass

    def event(self, kind: str, label: str, detail: dict | str = '') -> None:
        msg = SessionEvent()
        set_stamp_ns(msg.header.stamp, step_ns(self.cell.step))
        msg.kind = kind
        msg.label = label
        msg.detail = detail if isinstance(detail, str) else json.dumps(detail)
        self.cell._record(names.SESSION_EVENTS, msg)

    def trigger(self, name: str) -> str:
        if name == names.SAFETY_RESET:
            ok, message = self.cell.reset()
            if not ok:
                raise ProtocolError(f'{name} refused: {message}')
            return message
        if name in (names.OPERATOR_VENT, names.PATIENT_VENT):
            self.cell.manual_vent(name.rsplit('/', 1)[1])
            return f'vented by {name}'
        raise ProtocolError(f'{name}: no such service in process')

    def set_mode(self, mode: str, **kw: Any) -> str:
        ok, message = self.cell.set_mode(ModeRequest(mode=mode, **kw))
        if not ok:
            raise ModeRefused(mode, message)
        return message

    def set_plant(self, **params: Any) -> None:
        self.cell.set_plant({name.replace('__', '.'): value for name, value in params.items()})

    def wait_armed(self, timeout: float) -> None:
        if not self.safety_armed:
            raise ProtocolError(f'safety not armed: {self.safety_message}')

    @property
    def safety_armed(self) -> bool:
        return self.cell.safety.state is SafetyState.ARMED

    @property
    def safety_message(self) -> str:
        return self.cell.safety.status_message()

    def trainer_share(self) -> Any:
        return self.cell.ground_truth.trainer_share.copy()

    def wait_sim(self, seconds: float, label: str,
                 sample: Callable[[], None] | None = None) -> None:
        start = self.now
        target = self.held_step + steps_in(seconds)
        chunk = SAMPLE_HOLD_STEPS     # steps between checks (as the graph driver's samples)
        last_print = time.monotonic() - 0.4
        while self.held_step < target:
            self.held_step = min(target, self.held_step + chunk)
            self.cell.advance_to(self.held_step)
            if self.armed and self.cell.tripped is not None:
                f = self.cell.tripped
                raise SafetyVented(f'safety vented during {label}: {f.name} ({f.message})')
            if sample is not None:
                sample()
            if self.progress:
                last_print = self.show_wait(start, seconds, label, last_print)
        if self.progress:
            self.show_wait(start, seconds, label, None)


def node_parameters(graph: Any, *, keep_hold: bool = True) -> dict[str, dict[str, Any]]:
    """Every node's start-up parameters in a loaded graph (``load_graph``): node name ->
    ``NodeSpec.parameter_values``. ``keep_hold=False`` leaves out the plant's ``hold_at_step``,
    which in process holds nothing (the runner's driver advances the loop to its held step)."""
    params = {name: spec.parameter_values() for name, spec in graph.nodes.items()}
    if not keep_hold:
        params['plant'].pop('hold_at_step', None)
    return params


def graph_parameters(opts: ProtocolOptions) -> dict[str, dict[str, Any]]:
    """Every node's start-up parameters, as the session's graph (``session_graph``) gives them."""
    return node_parameters(session_graph(opts, opts.out / 'logs'))


def run_protocol_inprocess(opts: ProtocolOptions, progress: bool = True,
                           topics: tuple[str, ...] | None = None) -> Path:
    """One subject's session in process (:func:`pam_pogo_control.protocol.run_protocol`'s
    twin): the same order, conditions, bag layout and ``protocol.json``."""
    session, subject_file, order, order_seed = prepare_session(opts)
    params = node_parameters(session_graph(opts, opts.out / 'logs'), keep_hold=False)
    recorder = InProcessRecorder(topics)
    cell = InProcessWorkcell(params, recorder)
    log: list[dict[str, Any]] = []
    interrupted = False
    error = None
    node_params = {f'/{name}': values for name, values in params.items()}
    try:
        driver = InProcessDriver(cell, opts, progress=progress)
        driver.wait_sim(driver.step_s, 'starting')
        recorder.start((session / 'bag').resolve(), step_ns(cell.step),
                       subject=opts.subject,
                       notes=json.dumps({'order': order, 'order_seed': order_seed,
                                         'seed': opts.seed}),
                       parameters=node_params, recorder_params=params.get('recorder', {}))
        driver.event('protocol', opts.subject, {'order': order, 'order_seed': order_seed,
                                                'durations': opts.durations})
        try:
            driver.run(order, log)
        finally:
            driver.trigger(names.OPERATOR_VENT)
            recorder.stop(node_params)
    except KeyboardInterrupt:
        interrupted = True
        print('\nprotocol: interrupted: robot vented, bag kept', file=sys.stderr)
    except ProtocolError as exc:
        error = str(exc)
        raise
    finally:
        write_protocol_json(session, opts, subject_file, order, order_seed, log, interrupted,
                            engine='inprocess', error=error)
    if interrupted:
        raise KeyboardInterrupt
    return session
