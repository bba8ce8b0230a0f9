"""Fault injection into a running lockstep graph (issue 5): one test per fault class.

Three graphs, every node a real process started by pam_pogo_common.launcher:

* kinematics, replay and safety, with this process as plant and controller. The stand-in plant
  uses the project's pneumatics (:class:`pam_pogo_core.pneumatics.CylinderBank`: relief valves,
  chamber law) and geometry (cylinder lengths of a walking-like pelvis/POGO motion), so sensor
  faults are injected where the hardware would produce them (the simulated plant has no
  fault-injection hook yet): a corrupted potentiometer length goes through the real kinematics
  solver and its redundancy residual, an over-speed through its velocity filter, a NaN, a
  stopped stream, a killed kinematics or replay process. It publishes step k (``/clock``,
  cylinder states), waits (bounded, like the plant's lockstep timeout) for the kinematic state,
  gait phase and safety heartbeat of step k, and advances with the vent command it received.
* the same plus the real controller, whose valve commands the stand-in plant applies: a valve
  stuck open to supply makes force tracking fail.
* the real plant, kinematics, controller, replay and safety: the controller or the safety
  process killed (the plant's dead-man), rotation past a limit, the manual switches.

Each test asserts: vented within the monitor's configured reaction time (the sim-time latency
from fault onset to the vent command and to every chamber at atmosphere is printed and
collected), the fault is named correctly, a reset is refused while the fault persists and
accepted after, and no node of the graph died (Graph.poll()) other than the one killed.
"""
from __future__ import annotations

import importlib.util
import math
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.graph   # node processes over DDS (not in make test-quick)

DT = 0.002
WAIT = 60.0              # wall-clock bound for anything that should happen (shared machine)
LOCKSTEP_TIMEOUT_S = 2.0  # a node silent this long (wall) is not waited for (it is dead)
AT_ATMOSPHERE_PA = 2000.0  # "at atmosphere": every chamber within this of atmosphere
VENT_DUMP_S = 0.02       # relief valves empty a chamber within this (geometry.yaml vent orifice)

GRAPH_NODES = ['kinematics', 'replay', 'safety']
FULL_GRAPH_MODULES = {
    'plant': 'pam_pogo_sim.plant_node',
    'kinematics': 'pam_pogo_control.kinematics_node',
    'controller': 'pam_pogo_control.controller_node',
    'replay': 'pam_pogo_control.replay_node',
}
RESULTS: dict[str, dict[str, float]] = {}


def missing_nodes() -> list[str]:
    """Nodes of the full graph whose module is not there yet (for the soak benchmark)."""
    return [n for n, m in FULL_GRAPH_MODULES.items() if importlib.util.find_spec(m) is None]


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _stamp(t: float, msg) -> None:
    msg.sec, msg.nanosec = divmod(int(round(t * 1e9)), 1_000_000_000)


def walking_pose(t: float) -> np.ndarray:
    """A gait-like task position (9,) at time t: lateral sway, bounce, rotation, hip/knee swing."""
    w = 2 * math.pi / 1.1
    return np.array([0.005 * math.sin(w * t), 0.02 * math.sin(w * t), 0.01 * math.sin(2 * w * t),
                     0.06 * math.sin(w * t + 0.3), 0.03 * math.sin(w * t - 0.5),
                     0.25 * math.sin(w * t), 0.40 + 0.02 * math.sin(w * t + 1.0),
                     -0.25 * math.sin(w * t), 0.40 - 0.02 * math.sin(w * t + 1.0)])


@dataclass
class Sample:
    t: float
    vented: bool
    max_gauge_pa: float


class Workcell:
    """Real kinematics, replay and safety processes; this process is the plant and controller.

    With ``real_controller`` the controller is a real process too: the stand-in plant then
    waits (bounded) for its valve command of each step and applies it to the chambers, with
    ``stuck_valve_a`` (spool per cylinder, NaN = healthy) overriding the cap-side valves.
    """

    def __init__(self, graph, client, *, real_controller: bool = False) -> None:
        from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401 - importable check
        from pam_pogo_msgs.msg import (ControllerStatus, CylinderStates, Footswitches, GaitPhase,
                                       Heartbeat, KinematicState, SafetyStatus, VentCommand)
        from rosgraph_msgs.msg import Clock
        from std_srvs.srv import Trigger

        from pam_pogo_common import qos
        from pam_pogo_core import topics
        from rostest_helpers import TRANSITIONS
        from pam_pogo_core.geometry import load_geometry
        from pam_pogo_core.pneumatics import CylinderBank
        from pam_pogo_core.safety import VentCount, config_from_file

        self.graph, self.client = graph, client
        self.msgs = dict(Clock=Clock, CylinderStates=CylinderStates, Footswitches=Footswitches,
                         ControllerStatus=ControllerStatus, Trigger=Trigger,
                         SafetyStatus=SafetyStatus)
        self.geom = load_geometry()
        self.cfg = config_from_file('safety.yaml')
        self.bank = CylinderBank(self.geom)
        self.atm = self.geom.atmosphere_pa
        self.cond = threading.Condition()
        self.k = 0
        self.pose = walking_pose
        self.length_offset = np.zeros(10)
        self.nan_length = False
        self.silent: set[str] = set()
        self.force_error = np.zeros(10)
        self.real_controller = real_controller
        self.valve = (np.zeros(10), np.zeros(10))
        self.valve_step = -1
        self.valve_last_wall = time.monotonic()
        self.stuck_valve_a = np.full(10, np.nan)
        self.ctl_error: dict[int, np.ndarray] = {}
        self.vent_cmd = True             # the plant latches the vent until /plant/reset_vent
        self.vented = True
        self.samples: list[Sample] = []
        self.heartbeat_step = -1
        self.vent_count = VentCount()    # as the plant: each numbered vent command once
        self.kin_step = -1
        self.kin_velocity: dict[int, np.ndarray] = {}
        self.phase_step = -1
        self.vents: list = []
        self.statuses: list = []
        self.kin_last_wall = time.monotonic()
        self.phase_last_wall = time.monotonic()
        self._prev_len = None
        n = client.node
        self.pub = {
            'clock': n.create_publisher(Clock, topics.CLOCK, qos.LOOP),
            'cylinder_states': n.create_publisher(CylinderStates, topics.CYLINDER_STATES, qos.LOOP),
            'footswitches': n.create_publisher(Footswitches, topics.FOOTSWITCHES, qos.LOOP),
            'controller_status': n.create_publisher(ControllerStatus, topics.CONTROLLER_STATUS,
                                                    qos.LOOP),
        }
        self.endpoints = [
            self.pub['cylinder_states'], self.pub['footswitches'],
            n.create_subscription(Heartbeat, topics.SAFETY_HEARTBEAT, self._on_heartbeat,
                                  qos.LOOP),
            n.create_subscription(KinematicState, topics.KINEMATIC_STATE, self._on_kin,
                                  qos.LOOP),
            n.create_subscription(GaitPhase, topics.GAIT_PHASE, self._on_phase, qos.LOOP),
            n.create_subscription(VentCommand, topics.VENT, self._on_vent, TRANSITIONS),
            n.create_subscription(SafetyStatus, topics.SAFETY_STATUS, self._on_status,
                                  TRANSITIONS)]
        n.create_service(Trigger, topics.PLANT_RESET_VENT, self._on_reset_vent)
        if real_controller:
            from pam_pogo_msgs.msg import ValveCommands
            self.endpoints.append(n.create_subscription(
                ValveCommands, topics.VALVE_COMMANDS, self._on_valves, qos.LOOP))
            n.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, self._on_ctl,
                                  qos.LOOP)

    # -- callbacks (spin thread) --
    def _notify(self) -> None:
        with self.cond:
            self.cond.notify_all()

    def _on_heartbeat(self, msg) -> None:
        # As the real plant (VentCount): a vent command not seen yet vents at once, whichever of
        # the heartbeat and /pam/vent brings it first (the heartbeat is the lockstep handshake,
        # the vent topic is not). Noted before the step, which this heartbeat releases.
        if self.vent_count.on_heartbeat(int(msg.vents), _ns(msg.header.stamp)):
            self.vent_cmd = True
        self.heartbeat_step = max(self.heartbeat_step, int(msg.step))
        self._notify()

    def _on_kin(self, msg) -> None:
        self.kin_step = max(self.kin_step, int(msg.step))
        self.kin_velocity[int(msg.step)] = np.array(msg.velocity)
        self.kin_last_wall = time.monotonic()
        self._notify()

    def _on_phase(self, msg) -> None:
        self.phase_step = max(self.phase_step, int(msg.step))
        self.phase_last_wall = time.monotonic()
        self._notify()

    def _on_valves(self, msg) -> None:
        if int(msg.step) > self.valve_step:
            self.valve = (np.array(msg.valve_a), np.array(msg.valve_b))
            self.valve_step = int(msg.step)
            self.valve_last_wall = time.monotonic()
        self._notify()

    def _on_ctl(self, msg) -> None:
        self.ctl_error[int(msg.step)] = np.array(msg.force_error_n)

    def _on_vent(self, msg) -> None:
        self.vents.append(msg)
        if msg.vent and self.vent_count.on_command(int(msg.number), _ns(msg.header.stamp)):
            self.vent_cmd = True
        self._notify()

    def _on_status(self, msg) -> None:
        self.statuses.append(msg)
        self._notify()

    def _on_reset_vent(self, request, response):
        # The real plant honours this only while the safety heartbeat is fresh (issue 2).
        response.success = self.heartbeat_step >= self.k - 10
        if response.success:
            self.vent_cmd = False
            response.message = 'relief valves closed'
        else:
            response.message = 'refused: safety heartbeat stale'
        return response

    # -- helpers --
    @property
    def status(self):
        return self.statuses[-1] if self.statuses else None

    @property
    def armed(self) -> bool:
        return self.status is not None and self.status.state == self.status.STATE_ARMED

    def wait_until(self, predicate, what: str, timeout: float = WAIT) -> None:
        deadline = time.monotonic() + timeout
        with self.cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f'timed out after {timeout} s waiting for {what}\n'
                                       + self.logs())
                self.cond.wait(min(left, 0.05))

    def logs(self) -> str:
        return '\n'.join(f'--- {n} log:\n{self.graph.log_tail(n, 15)}' for n in GRAPH_NODES)

    def _wait_stream(self, attr: str, wall_attr: str, k: int) -> None:
        """Wait for a node's output of step k, unless it has been silent (dead) for a while."""
        def ready() -> bool:
            return (getattr(self, attr) >= k
                    or time.monotonic() - getattr(self, wall_attr) > LOCKSTEP_TIMEOUT_S)
        self.wait_until(ready, f'{attr} of step {k}')

    def step(self, n: int = 1) -> None:
        m = self.msgs
        for _ in range(n):
            k, t = self.k, self.k * DT
            task = self.pose(t)
            from pam_pogo_core.geometry import cylinder_lengths
            length = cylinder_lengths(self.geom, task)
            vel = np.zeros(10) if self._prev_len is None else (length - self._prev_len) / DT
            self._prev_len = length
            if self.real_controller:
                # The command answering the previous sample; a stuck valve ignores it.
                va, vb = self.valve
                va = np.where(np.isnan(self.stuck_valve_a), va, self.stuck_valve_a)
            else:
                # Stand-in controller: hold ~2.5 bar in every chamber while armed (valves
                # closed and ignored while vented), so venting has something to dump.
                va, vb = np.clip((2.5e5 - self.bank.p) / 5e4, -1.0, 1.0)
            self.bank.step(length, vel, va, vb, self.vented, DT)
            sensed = length + self.length_offset
            if self.nan_length:
                sensed = sensed.copy()
                sensed[4] = math.nan
            self._publish_sample(k, t, sensed)
            self.samples.append(Sample(t, self.vented,
                                       float(np.max(np.abs(self.bank.p - self.atm)))))
            if 'cylinder_states' not in self.silent:
                self._wait_stream('kin_step', 'kin_last_wall', k)
                self._wait_stream('phase_step', 'phase_last_wall', k)
                self.wait_until(lambda: self.heartbeat_step >= k, f'safety heartbeat {k}')
            else:
                # Only /clock runs, as when the plant advances on its lockstep timeout.
                time.sleep(0.01)
            if self.real_controller:
                self._wait_stream('valve_step', 'valve_last_wall', k)
            # Like the real controller, answer only a kinematic state of this step.
            elif 'controller_status' not in self.silent and self.kin_step >= k:
                st = m['ControllerStatus']()
                _stamp(t, st.header.stamp)
                st.step = k
                st.mode = 'backdrive' if self.armed else 'safe'
                st.force_error_n = self.force_error
                self.pub['controller_status'].publish(st)
            # The plant applies the newest vent command when it advances.
            self.vented = self.vent_cmd
            self.k += 1

    def _publish_sample(self, k: int, t: float, sensed: np.ndarray) -> None:
        m = self.msgs
        clock = m['Clock']()
        _stamp(t, clock.clock)
        self.pub['clock'].publish(clock)
        if 'cylinder_states' not in self.silent:
            cs = m['CylinderStates']()
            _stamp(t, cs.header.stamp)
            cs.header.frame_id = 'pam_base'
            cs.step = k
            cs.length_m = sensed
            cs.pressure_a_pa = self.bank.p_a.copy()
            cs.pressure_b_pa = self.bank.p_b.copy()
            cs.supply_pressure_pa = self.bank.params.supply_pa
            cs.vented = self.vented
            self.pub['cylinder_states'].publish(cs)
            fs = m['Footswitches']()
            _stamp(t, fs.header.stamp)
            fs.step = k
            self.pub['footswitches'].publish(fs)

    def prime(self) -> None:
        """Publish the current step's sample without stepping (as a lockstep plant re-publishes
        its sample until the loop closes): what the nodes' activation waits for."""
        from pam_pogo_core.geometry import cylinder_lengths
        t = self.k * DT
        sensed = cylinder_lengths(self.geom, self.pose(t)) + self.length_offset
        self._publish_sample(self.k, t, sensed)

    def bring_up(self, names: list[str] | None = None) -> None:
        """Configure and activate the graph's nodes (or ``names``), this stand-in matched to
        them first and feeding its current sample meanwhile."""
        from rostest_helpers import bring_up_feeding, wait_matched
        self.graph.configure(names)
        wait_matched(self.client, self.endpoints)
        bring_up_feeding(self.graph, self.prime, configure=False, names=names)

    def arm(self) -> None:
        """Reset until accepted (the graph may need a few steps to be healthy), then settle."""
        Trigger = self.msgs['Trigger']
        # A restarted node's streams reach this client and the safety node through separate
        # discoveries: retry for WAIT seconds of wall time, not a fixed number of tries.
        deadline = time.monotonic() + WAIT
        while True:
            self.step(15)
            res = self.client.call(Trigger, '/safety/reset', Trigger.Request(), WAIT)
            if res.success or time.monotonic() > deadline:
                break
            time.sleep(0.05)
        assert res.success, res.message
        self.wait_until(lambda: self.armed, 'status ARMED')
        self.step(60)                    # re-arm, pressurize
        assert not self.vented and self.armed, self.status.message
        assert min(s.max_gauge_pa for s in self.samples[-5:]) > 2e4   # chambers pressurized

    def wait_streams(self) -> None:
        """Step slowly until kinematics and replay answer every sample (start-up, restart)."""
        deadline = time.monotonic() + WAIT

        def behind() -> bool:
            answered = min(self.kin_step, self.phase_step,
                           self.valve_step if self.real_controller else self.k)
            return answered < max(self.k - 1, 0)
        while behind():
            assert time.monotonic() < deadline, f'graph not answering\n{self.logs()}'
            self.step(1)
            time.sleep(0.02)             # the nodes import and discover in wall time

    def restart(self, node: str) -> None:
        """Start a killed node again, bring it up and step until its stream is back."""
        self.graph.start_node(node)
        self.bring_up([node])
        self.wait_streams()

    def reset(self):
        Trigger = self.msgs['Trigger']
        return self.client.call(Trigger, '/safety/reset', Trigger.Request(), WAIT)

    def run_until_vented(self, max_steps: int = 600) -> None:
        for _ in range(max_steps):
            self.step(1)
            if self.status.state == self.status.STATE_VENTED and self.samples[-1].vented:
                break
        # a few more so the chambers can empty
        self.step(int(VENT_DUMP_S / DT) + 2)
        assert self.status.state == self.status.STATE_VENTED, self.status.message

    def latency(self, onset_t: float, name: str) -> dict[str, float]:
        """Sim-time latencies from fault onset: vent command, relief valves open, atmosphere."""
        vent = next(v for v in reversed(self.vents) if v.vent and v.reason == name)
        cmd = _t(vent.header.stamp) - onset_t
        opened = next(s.t for s in self.samples if s.t >= onset_t and s.vented) - onset_t
        atm = next(s.t for s in self.samples
                   if s.t >= onset_t and s.vented and s.max_gauge_pa < AT_ATMOSPHERE_PA) - onset_t
        out = {'to_vent_command_ms': 1e3 * cmd, 'to_relief_open_ms': 1e3 * opened,
               'to_atmosphere_ms': 1e3 * atm,
               'configured_reaction_ms': 1e3 * self.cfg.reaction_time_s(name)}
        RESULTS[name] = out
        print(f'\n{name}: onset -> vent command {out["to_vent_command_ms"]:.1f} ms, relief '
              f'valves open {opened * 1e3:.1f} ms, all chambers at atmosphere {atm * 1e3:.1f} ms '
              f'sim time (configured reaction {out["configured_reaction_ms"]:.1f} ms)')
        return out

    def check_fault(self, name: str, onset_t: float) -> dict[str, float]:
        st = self.status
        assert st.fault_name == name, st.message
        lat = self.latency(onset_t, name)
        assert lat['to_vent_command_ms'] <= lat['configured_reaction_ms'] + 1e-6
        # The plant applies the vent when it advances, from the first heartbeat that carries
        # the new vent count (or /pam/vent, if it comes first): 1 to 3 steps after the command,
        # the step of the sample that tripped, or later when the deciding message (kinematics,
        # controller status) is processed after the plant already published the next sample.
        assert lat['to_relief_open_ms'] <= lat['to_vent_command_ms'] + 3 * DT * 1e3 + 1e-6
        assert lat['to_atmosphere_ms'] <= lat['to_relief_open_ms'] + VENT_DUMP_S * 1e3 + 1e-6
        return lat

    def assert_refused(self, name: str) -> None:
        self.step(5)
        res = self.reset()
        assert not res.success and name.split('_', 1)[-1] in res.message, res.message
        assert not self.armed

    def assert_accepted_after(self) -> None:
        self.arm()

    def assert_graph_alive(self, except_: tuple[str, ...] = ()) -> None:
        dead = [(n, rc) for n, rc in self.graph.poll() if n not in except_]
        assert not dead, f'nodes died: {dead}\n{self.logs()}'
        for n in GRAPH_NODES:
            if n not in except_:
                assert self.graph.alive(n), f'{n} is not running\n{self.logs()}'


@pytest.fixture(scope='module')
def workcell(tmp_path_factory):
    """One lockstep graph for the module (node start-up is the expensive part); its own domain."""
    from rostest_helpers import TestClient, own_graph
    try:
        with own_graph(tmp_path_factory, 'safety_faults', GRAPH_NODES,
                       stop_timeout=3.0) as (graph, domain):
            with TestClient('safety_faults_plant', domain_id=domain,
                            use_sim_time=False) as client:
                wc = Workcell(graph, client)
                wc.bring_up()
                wc.wait_until(lambda: wc.status is not None, 'the latched safety status')
                wc.wait_streams()
                yield wc
    finally:
        if RESULTS:
            print('\nsafety fault latencies (sim time, ms):')
            for name, r in RESULTS.items():
                print(f'  {name:30s} command {r["to_vent_command_ms"]:6.1f}  relief '
                      f'{r["to_relief_open_ms"]:6.1f}  atmosphere {r["to_atmosphere_ms"]:6.1f}'
                      f'  (configured {r["configured_reaction_ms"]:.1f})')


@pytest.fixture
def wc(workcell):
    """Each test starts armed, with nominal signals, and leaves the graph re-armable."""
    workcell.pose = walking_pose
    workcell.length_offset[:] = 0.0
    workcell.nan_length = False
    workcell.silent = set()
    workcell.force_error[:] = 0.0
    for name in GRAPH_NODES:
        if not workcell.graph.alive(name):
            workcell.restart(name)
    workcell.arm()
    yield workcell
    workcell.assert_graph_alive()


def test_corrupted_cylinder_length_trips_the_redundancy_check(wc):
    onset = wc.k * DT
    wc.length_offset[2] = 0.010          # the lateral left cylinder reads 1 cm long
    wc.run_until_vented()
    wc.check_fault('kinematics_redundancy', onset)
    wc.assert_refused('kinematics_redundancy')
    wc.length_offset[2] = 0.0
    wc.assert_accepted_after()


def test_over_speed(wc):
    t0 = wc.k * DT
    base = walking_pose

    def fast(t: float) -> np.ndarray:
        x = base(t)
        x[1] += 0.06 * math.sin(2 * math.pi * 6.0 * (t - t0))   # 2.3 m/s peak lateral
        return x
    wc.pose = fast
    wc.run_until_vented()
    assert 'y' in wc.status.message
    # Onset: the first sample whose velocity, as the kinematics node filtered it, is over.
    limit = wc.cfg.pelvis_velocity_limit[1]
    onset_k = min(k for k, v in wc.kin_velocity.items() if k * DT >= t0 and abs(v[1]) > limit)
    wc.check_fault('pelvis_overspeed', onset_k * DT)
    wc.assert_refused('overspeed')           # still oscillating fast
    wc.pose = base
    wc.step(100)
    wc.assert_accepted_after()


def test_rotation_past_the_limit(wc):
    limit = wc.cfg.rotation_limit_rad
    t0 = wc.k * DT
    base = walking_pose

    def turning(t: float) -> np.ndarray:
        x = base(t)
        x[3] = min(1.0 * (t - t0), 0.75)  # 1 rad/s towards 43 deg, then held
        return x
    onset = t0 + math.ceil((limit / 1.0) / DT) * DT
    wc.pose = turning
    wc.run_until_vented()
    wc.check_fault('rotation_limit', onset)
    assert wc.status.fault_value > limit
    wc.assert_refused('rotation_limit')
    wc.pose = base
    wc.step(10)
    wc.assert_accepted_after()


def test_nan_sensor_value(wc):
    onset = wc.k * DT
    wc.nan_length = True
    wc.run_until_vented()
    lat = wc.check_fault('nonfinite_cylinder_states', onset)
    assert lat['to_vent_command_ms'] == pytest.approx(0.0, abs=1e-6)   # the same sample
    wc.assert_refused('nonfinite_cylinder_states')
    wc.nan_length = False
    wc.assert_accepted_after()


@pytest.mark.parametrize('stream', ['cylinder_states', 'controller_status'])
def test_a_stream_that_stops_trips_its_watchdog(wc, stream):
    """The plant's samples or the controller's status stop: that stream's watchdog vents."""
    onset = (wc.k - 1) * DT               # the last sample seen
    wc.silent = {stream}
    wc.run_until_vented(max_steps=100)
    wc.check_fault(f'watchdog_{stream}', onset)
    wc.assert_refused(stream)
    wc.silent = set()
    wc.assert_accepted_after()


@pytest.mark.parametrize('node, stream', [('kinematics', 'kinematic_state'),
                                          ('replay', 'gait_phase')])
def test_killed_node_trips_its_watchdog(wc, node, stream):
    wc.graph.kill(node)
    wc.wait_until(lambda: not wc.graph.alive(node), f'{node} to die')
    last = {'kinematic_state': wc.kin_step, 'gait_phase': wc.phase_step}[stream]
    onset = last * DT
    wc.run_until_vented(max_steps=100)
    wc.check_fault(f'watchdog_{stream}', onset)
    wc.assert_refused(stream)
    assert [n for n, _ in wc.graph.poll()] == [node]   # only the killed one died
    wc.assert_graph_alive(except_=(node,))
    wc.restart(node)
    wc.arm()


@pytest.mark.parametrize('switch', ['operator_vent', 'patient_vent'])
def test_manual_switch(wc, switch):
    Trigger = wc.msgs['Trigger']
    onset = (wc.k - 1) * DT               # pressed between two samples
    res = wc.client.call(Trigger, f'/safety/{switch}', Trigger.Request(), WAIT)
    assert res.success
    wc.wait_until(lambda: wc.status.fault_name == switch, 'the switch fault')
    wc.run_until_vented(max_steps=50)
    lat = wc.latency(onset, switch)
    assert lat['to_relief_open_ms'] <= 2 * DT * 1e3 + 1e-6
    wc.assert_accepted_after()            # nothing persists after a switch


@pytest.fixture
def with_controller(tmp_path, domain_id, monkeypatch):
    """Kinematics, controller, replay and safety processes; the stand-in plant applies the
    real controller's valve commands to the project's pneumatics."""
    from rostest_helpers import TestClient
    from test_safety_node import quiet_domain

    from pam_pogo_common.launcher import load_graph
    domain_id = quiet_domain(domain_id, monkeypatch)
    nodes = GRAPH_NODES + ['controller']
    graph = load_graph('graph.yaml', domain_id=domain_id, only=nodes, log_dir=tmp_path)
    graph.start()
    try:
        with TestClient('safety_valve_plant', domain_id=domain_id) as client:
            wc = Workcell(graph, client, real_controller=True)
            wc.bring_up()
            wc.wait_until(lambda: wc.status is not None, 'the latched safety status')
            wc.wait_streams()
            wc.arm()
            yield wc
            dead = graph.poll()
            assert not dead, f'nodes died: {dead}\n{wc.logs()}'
    finally:
        graph.stop(timeout=3.0)


def test_stuck_valve_fails_force_tracking(with_controller):
    wc = with_controller
    wc.step(100)                          # backdrive, tracking the weight compensation
    assert wc.armed and max(np.max(np.abs(e)) for k, e in wc.ctl_error.items()
                            if k > wc.k - 50) < wc.cfg.force_error_max_n[3]
    k_stuck = wc.k
    wc.stuck_valve_a[3] = 1.0             # cap-side valve of pam_r1 stuck open to supply
    wc.run_until_vented(max_steps=int(wc.cfg.force_error_window_s / DT) + 200)
    limit = wc.cfg.force_error_max_n[3]
    onset_k = min(k for k, e in wc.ctl_error.items() if k >= k_stuck and abs(e[3]) > limit)
    wc.check_fault('force_tracking', onset_k * DT)
    assert 'pam_r1' in wc.status.message
    # Vented, tracking cannot be judged: the reset is accepted after the hold-off, and with the
    # valve still stuck the fault trips again one window after re-arming.
    wc.arm()
    wc.run_until_vented(max_steps=int(wc.cfg.force_error_window_s / DT) + 200)
    assert wc.status.fault_name == 'force_tracking'
    wc.stuck_valve_a[3] = np.nan          # valve repaired
    wc.arm()
    wc.step(200)
    assert wc.armed, wc.status.message


# ------------------------------------------------------------------ the full graph
FULL_NODES = ['plant', 'kinematics', 'controller', 'replay', 'safety']
PLANT_LOCKSTEP_TIMEOUT_S = 1.0
needs_full_graph = pytest.mark.skipif(bool(missing_nodes()),
                                      reason=f'graph not built yet: {", ".join(missing_nodes())}')


class FullGraph:
    """The real plant, kinematics, controller, replay and safety in lockstep; this process only
    watches (cylinder states as the plant publishes them), calls services and kills processes."""

    def __init__(self, graph, client) -> None:
        from pam_pogo_msgs.msg import (ControllerStatus, CylinderStates, Heartbeat, ModeState,
                                       SafetyStatus, VentCommand)
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from pam_pogo_common import qos
        from pam_pogo_core import topics
        from rostest_helpers import TRANSITIONS
        from pam_pogo_core.geometry import load_geometry
        self.graph, self.client = graph, client
        self.atm = load_geometry().atmosphere_pa
        self.cond = threading.Condition()
        self.samples: list[Sample] = []
        self.step = -1
        self.heartbeat_t = -1.0
        self.controller_t = -1.0
        self.vents: list = []
        self.statuses: list = []
        self.mode = None
        n = client.node
        # Every sample (a latency is the first vented one): a reader queue deep enough for this
        # client starved for seconds; the loop's own keep-last 10 lost 40 steps on a loaded run.
        n.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on_cyl,
                              QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE))
        n.create_subscription(Heartbeat, topics.SAFETY_HEARTBEAT, self._on_hb, qos.LOOP)
        n.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS, self._on_ctl, qos.LOOP)
        n.create_subscription(VentCommand, topics.VENT, self._on_vent, TRANSITIONS)
        n.create_subscription(SafetyStatus, topics.SAFETY_STATUS, self._on_status, TRANSITIONS)
        n.create_subscription(ModeState, topics.MODE, self._on_mode, TRANSITIONS)
        # The plant's own account of where the loop is (once a second, wall time), for a wait
        # that times out: a plant still stepping while this client's samples stopped is this
        # client out of the plant's graph; a plant that stopped is the loop.
        from diagnostic_msgs.msg import DiagnosticArray
        self.plant_diag: dict[str, str] = {}
        self.plant_diag_wall = -math.inf
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, qos.EVENTS)
        self.samples_wall = -math.inf

    def _notify(self) -> None:
        with self.cond:
            self.cond.notify_all()

    def _on_diag(self, m) -> None:
        for st in m.status:
            if st.name == 'plant: loop deadlines':
                self.plant_diag = {kv.key: kv.value for kv in st.values}
                self.plant_diag_wall = time.monotonic()

    def client_view(self) -> str:
        """What this client last heard of each stream and of the plant (a timeout's message)."""
        from pam_pogo_core import topics
        now = time.monotonic()
        node = self.client.node
        writers = {t: node.count_publishers(t) for t in (topics.CYLINDER_STATES,
                                                         topics.SAFETY_HEARTBEAT,
                                                         topics.DIAGNOSTICS)}
        d = self.plant_diag
        return (f'--- this client: {len(self.samples)} samples, the last step {self.step} at '
                f'{self.now:.3f} s sim, {now - self.samples_wall:.1f} s ago; heartbeat '
                f'{self.heartbeat_t:.3f} s, controller status {self.controller_t:.3f} s; writers '
                f'seen {writers}; the plant\'s /diagnostics {now - self.plant_diag_wall:.1f} s '
                f'ago: step {d.get("step")}, hold_at_step {d.get("hold_at_step")}, waits for '
                f'{d.get("waits_for")}, newest heartbeat step {d.get("newest_heartbeat_step")}')

    def _on_cyl(self, m) -> None:
        self.samples_wall = time.monotonic()
        p = max(float(np.max(np.abs(m.pressure_a_pa - self.atm))),
                float(np.max(np.abs(m.pressure_b_pa - self.atm))))
        self.samples.append(Sample(_t(m.header.stamp), bool(m.vented), p))
        self.step = int(m.step)
        self._notify()

    def _on_hb(self, m) -> None:
        self.heartbeat_t = _t(m.header.stamp)

    def _on_ctl(self, m) -> None:
        self.controller_t = _t(m.header.stamp)

    def _on_vent(self, m) -> None:
        self.vents.append(m)
        self._notify()

    def _on_status(self, m) -> None:
        self.statuses.append(m)
        self._notify()

    def _on_mode(self, m) -> None:
        self.mode = m
        self._notify()

    @property
    def status(self):
        return self.statuses[-1] if self.statuses else None

    @property
    def now(self) -> float:
        return self.samples[-1].t if self.samples else 0.0

    wait_until = Workcell.wait_until

    def logs(self) -> str:
        return self.client_view() + '\n' + '\n'.join(
            f'--- {n} log:\n{self.graph.log_tail(n, 15)}' for n in FULL_NODES)

    def run(self, seconds: float) -> None:
        """Let ``seconds`` of sim time pass from the graph's present (the heartbeat and the
        controller status, whose readers keep the newest) and this client's samples catch up
        to it (their deep queue may lag seconds behind on a loaded machine)."""
        end = max(self.now, self.heartbeat_t, self.controller_t) + seconds
        self.wait_until(lambda: self.now >= end, f'{seconds} s of sim time',
                        timeout=WAIT + 30.0 * seconds)

    def arm(self) -> None:
        from std_srvs.srv import Trigger
        deadline = time.monotonic() + WAIT
        while True:
            n = len(self.statuses)
            res = self.client.call(Trigger, '/safety/reset', Trigger.Request(), WAIT)
            if res.success:
                break
            assert time.monotonic() < deadline, res.message + '\n' + self.logs()
            self.run(0.05)
        if res.message != 'already armed':
            self.wait_until(lambda: any(st.state == st.STATE_ARMED
                                        for st in self.statuses[n:]), 'ARMED')
        self.run(0.3)                    # the controller pressurizes in backdrive
        assert self.status.state == self.status.STATE_ARMED, \
            f'vented again after arming: {self.status.message}\n{self.logs()}'
        assert not self.samples[-1].vented

    def reset(self):
        from std_srvs.srv import Trigger
        return self.client.call(Trigger, '/safety/reset', Trigger.Request(), WAIT)

    def restart(self, node: str) -> None:
        """Start a killed node again, bring it up (the running loop feeds its activation)
        and wait until the loop runs through it again."""
        self.graph.start_node(node)
        self.graph.configure([node])
        self.graph.activate([node])
        attr = {'controller': 'controller_t', 'safety': 'heartbeat_t'}.get(node)
        if attr is not None:
            self.wait_until(lambda: getattr(self, attr) >= self.now - 0.01,
                            f'{node} answering again', timeout=WAIT + 30.0)
            self.run(0.1)                # its first, slow steps

    def set_param(self, node: str, name: str, value) -> None:
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters
        pv = ParameterValue()
        if isinstance(value, (list, tuple)):
            pv.type, pv.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, list(value)
        else:
            pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
        req = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        res = self.client.call(SetParameters, f'/{node}/set_parameters', req, WAIT)
        assert res.results[0].successful, res.results[0].reason

    def latency(self, onset_t: float, name: str) -> dict[str, float]:
        vent = next(v for v in reversed(self.vents) if v.vent and v.reason == name)
        cmd = _t(vent.header.stamp) - onset_t
        return self._plant_latency(onset_t, name, cmd)

    def _plant_latency(self, onset_t: float, name: str, cmd: float) -> dict[str, float]:
        opened = next(s.t for s in self.samples if s.t >= onset_t and s.vented) - onset_t
        atm = next(s.t for s in self.samples
                   if s.t >= onset_t and s.vented and s.max_gauge_pa < AT_ATMOSPHERE_PA) - onset_t
        out = {'to_vent_command_ms': 1e3 * cmd, 'to_relief_open_ms': 1e3 * opened,
               'to_atmosphere_ms': 1e3 * atm, 'configured_reaction_ms': math.nan}
        RESULTS[f'{name} (full graph)'] = out
        print(f'\n{name} (full graph): onset -> vent command {1e3 * cmd:.1f} ms, relief valves '
              f'open {opened * 1e3:.1f} ms, all chambers at atmosphere {atm * 1e3:.1f} ms sim')
        return out

    def vented_after(self, t0: float) -> bool:
        return any(s.vented and s.t >= t0 and s.max_gauge_pa < AT_ATMOSPHERE_PA
                   for s in self.samples[-50:])


@pytest.fixture(scope='module')
def full_graph(tmp_path_factory):
    from rostest_helpers import TestClient, own_graph
    # The plant's lockstep timeouts at 1 s (shipped: 3 s), the wall time the killed-node tests
    # wait for the plant to step on without the node (the dead-man for a killed safety node).
    params = {'plant': {'subject_file': 'subjects/UNI1.yaml', 'seed': 5,
                        'lockstep_timeout_s': PLANT_LOCKSTEP_TIMEOUT_S,
                        'lockstep_heartbeat_timeout_s': PLANT_LOCKSTEP_TIMEOUT_S}}
    with own_graph(tmp_path_factory, 'safety_full_graph', FULL_NODES,
                   params=params) as (graph, domain):
        with TestClient('safety_full_graph', domain_id=domain, use_sim_time=True) as client:
            fg = FullGraph(graph, client)
            graph.bring_up()
            fg.wait_until(lambda: fg.status is not None and fg.step > 10,
                          'the plant stepping and the safety status')
            yield fg


@pytest.fixture
def fg(full_graph):
    for name in FULL_NODES:
        if not full_graph.graph.alive(name):
            full_graph.restart(name)
    full_graph.arm()
    # Every stream the tests time against reaches the test client before a fault is injected.
    full_graph.wait_until(lambda: min(full_graph.controller_t, full_graph.heartbeat_t)
                          >= full_graph.now - 0.01, 'controller status and safety heartbeat')
    full_graph.killed = set()
    yield full_graph
    dead = [(n, rc) for n, rc in full_graph.graph.poll() if n not in full_graph.killed]
    assert not dead, f'nodes died: {dead}\n{full_graph.logs()}'


# The readers of the 500 Hz streams in the graph (docs/ARCHITECTURE.md, "Streams a late
# joiner must not miss"); their keep-last depths, which discovery does not carry (`ros2 topic
# info -v` shows UNKNOWN), are read from the nodes themselves in test_composition.py.
STREAM_READERS = [('/pam/cylinder_states', 'kinematics'), ('/pam/kinematic_state', 'controller'),
                  ('/pam/kinematic_state', 'replay'), ('/pam/reference', 'controller'),
                  ('/pam/valve_commands', 'plant'), ('/safety/heartbeat', 'plant')]


@needs_full_graph
def test_full_graph_stream_endpoints_are_reliable_and_volatile(full_graph):
    """What a remote client (`ros2 topic info -v`) sees of the live graph's 500 Hz streams:
    each documented reader and every writer reliable and volatile."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    node = full_graph.client.node
    for topic, reader in STREAM_READERS:
        infos = [i for i in node.get_subscriptions_info_by_topic(topic)
                 if i.node_name == reader]
        assert len(infos) == 1, (topic, reader, [i.node_name for i in
                                                 node.get_subscriptions_info_by_topic(topic)])
        writers = node.get_publishers_info_by_topic(topic)
        assert writers, topic
        for info in infos + writers:
            q = info.qos_profile
            assert (q.reliability, q.durability) == (
                ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE), (topic, info.node_name)


@needs_full_graph
def test_full_graph_killed_controller_vents(fg):
    fg.killed.add('controller')
    seen_before_kill = fg.controller_t
    fg.graph.kill('controller')
    fg.wait_until(lambda: not fg.graph.alive('controller'), 'controller to die')
    fg.wait_until(lambda: fg.status.state == fg.status.STATE_VENTED, 'the watchdog vent')
    assert fg.status.fault_name == 'watchdog_controller_status', fg.status.message
    onset = _t(fg.status.fault_stamp)    # its last status the safety node saw
    # The watchdog counts from the controller's last status the safety node got. A killed
    # writer's samples still on their way die with it, to either reader: a status can reach
    # the safety node and not this client (so: no newer than the last one this client got,
    # plus one step; by the vent, 10 steps later, every status sent has arrived), or this
    # client and not the safety node (seen: 0.342 s against 0.344 s heard here before the
    # kill). Older than this client's last one before the kill by the watchdog's timeout (plus
    # the step the plant may be ahead), and the safety node, armed until the kill, would have
    # vented before it.
    from pam_pogo_core.safety import config_from_file
    safety = config_from_file('safety.yaml')                           # the graph's, as shipped
    timeout = safety.watchdog_timeout_s[safety.watched_streams.index('controller_status')]
    assert seen_before_kill - timeout - DT - 1e-9 <= onset <= fg.controller_t + DT + 1e-9, \
        (onset, seen_before_kill, fg.controller_t)
    fg.run(0.05)
    lat = fg.latency(onset, 'watchdog_controller_status')
    assert lat['to_vent_command_ms'] == pytest.approx(20.0, abs=0.01)
    assert lat['to_atmosphere_ms'] <= 20.0 + 3 * DT * 1e3 + VENT_DUMP_S * 1e3
    res = fg.reset()
    assert not res.success and 'controller_status' in res.message
    assert [n for n, _ in fg.graph.poll()] == ['controller']
    fg.restart('controller')
    fg.arm()


@needs_full_graph
def test_full_graph_killed_safety_plant_dead_man_vents(fg):
    fg.killed.add('safety')
    fg.graph.kill('safety')
    fg.wait_until(lambda: not fg.graph.alive('safety'), 'safety to die')
    fg.wait_until(lambda: fg.samples[-1].vented, "the plant's dead-man")
    fg.run(0.05)
    # The last heartbeat, read once no more can come (read at the kill, a loaded client had
    # not yet taken the newest ones: 32 ms instead of 24).
    onset = fg.heartbeat_t
    lat = fg._plant_latency(onset, 'plant dead-man (safety killed)', math.nan)
    assert lat['to_relief_open_ms'] <= 20.0 + 2 * DT * 1e3 + 1e-6
    assert lat['to_atmosphere_ms'] <= 20.0 + 2 * DT * 1e3 + VENT_DUMP_S * 1e3
    assert [n for n, _ in fg.graph.poll()] == ['safety']
    # A restarted safety node starts vented and re-arms the plant on reset. Its heartbeats
    # (which restart() waits for) and its latched status are matched separately: wait for its
    # first status before reading it.
    seen = len(fg.statuses)
    fg.restart('safety')
    fg.wait_until(lambda: len(fg.statuses) > seen, "the restarted node's status")
    # Latched depth 1: the first status this client gets is the node's newest, which may
    # already name a stream not yet heard from (still vented).
    assert fg.status.state == fg.status.STATE_VENTED, fg.status.message
    assert fg.status.message.startswith('vented'), fg.status.message
    fg.arm()


@needs_full_graph
def test_full_graph_rotation_past_a_lowered_limit(fg):
    # The walker's own pelvic rotation passes a limit lowered at run time (the limit is
    # configurable); the robot is in backdrive.
    fg.set_param('safety', 'rotation_limit_rad', 0.005)
    try:
        fg.wait_until(lambda: fg.status.state == fg.status.STATE_VENTED, 'rotation vent')
        assert fg.status.fault_name == 'rotation_limit'
        onset = _t(fg.status.fault_stamp)
        fg.run(0.05)
        lat = fg.latency(onset, 'rotation_limit')
        assert lat['to_vent_command_ms'] <= 1e3 * (0.004 + DT) + 1e-6
    finally:
        fg.set_param('safety', 'rotation_limit_rad', 0.6981)
    fg.run(0.3)
    fg.arm()


@needs_full_graph
@pytest.mark.parametrize('switch', ['operator_vent', 'patient_vent'])
def test_full_graph_manual_switch(fg, switch):
    from std_srvs.srv import Trigger
    n = len(fg.vents)
    assert fg.client.call(Trigger, f'/safety/{switch}', Trigger.Request(), WAIT).success
    fg.wait_until(lambda: any(v.vent and v.reason == switch for v in fg.vents[n:]), 'the vent')
    # The press is timed by the safety node (the service runs in wall time while the graph
    # steps on): the latency that matters is from its vent command to the relief valves.
    pressed = next(_t(v.header.stamp) for v in fg.vents[n:] if v.reason == switch)
    fg.wait_until(lambda: fg.vented_after(pressed), 'chambers at atmosphere')
    lat = fg.latency(pressed, switch)
    # The lockstep plant does not wait for the vent topic: it applies the command when DDS
    # delivers it, typically the next step, but on this loaded machine up to tens of ms of
    # wall time later, i.e. a few steps of sim time.
    assert lat['to_relief_open_ms'] <= 50.0
    assert fg.status.fault_name == switch
    fg.arm()


@needs_full_graph
def test_full_graph_second_writer_on_valve_commands_vents_naming_both(fg):
    """A second writer on /pam/valve_commands (a stray `ros2 topic pub`, a controller started
    twice) while armed: the workcell vents naming both; while it is there a reset is refused;
    once it is gone the workcell re-arms."""
    from pam_pogo_msgs.msg import ValveCommands

    from pam_pogo_common import qos
    from pam_pogo_core import topics
    node = fg.client.node
    stray = node.create_publisher(ValveCommands, topics.VALVE_COMMANDS, qos.LOOP)
    try:
        fg.wait_until(lambda: fg.status.state == fg.status.STATE_VENTED, 'the second-writer vent')
        st = fg.status
        assert st.fault_name == 'second_writer', st.message
        assert topics.VALVE_COMMANDS in st.message
        # Both named (a node's name can reach the graph a moment after its endpoint: the
        # status then says so once it does).
        fg.wait_until(lambda: '/controller' in fg.status.message
                      and f'/{node.get_name()}' in fg.status.message, 'both writers named')
        fg.wait_until(lambda: fg.samples[-1].vented, 'the plant vented')
        res = fg.reset()
        assert not res.success and 'has 2 writers' in res.message, res.message
    finally:
        node.destroy_publisher(stray)
    fg.arm()                              # accepted once the stray writer left the graph


def run_soak(minutes: float, *, subject: str = 'UNI1',
             plant_lockstep_timeout_s: float | None = None) -> None:
    """Normal synchronized replay with the real safety node armed (the no-false-trip figure).

    Teaches ``subject`` in backdrive, then replays with synchronization for ``minutes`` of sim
    time in the lockstep graph (test/test_sync_graph.py's driver, with the real safety node)
    and prints ``safety.soak_*`` lines: sim and wall minutes, trips (every vent, with its fault
    name; the graph is re-armed and the replay resumed after each), and the peak fraction of
    each threshold seen (safety diagnostics), i.e. the margin left.
    """
    import tempfile

    os.environ['PAM_POGO_TEST_REAL_SAFETY'] = '1'
    import test_sync_graph as sg
    from diagnostic_msgs.msg import DiagnosticArray
    from pam_pogo_msgs.msg import SafetyStatus

    from pam_pogo_common import qos
    from pam_pogo_core import topics
    from rostest_helpers import TRANSITIONS
    sg.REAL_SAFETY = True
    from conftest import _next_domain
    domain = _next_domain()
    diags: list = []
    trips: list[str] = []
    plant = {} if plant_lockstep_timeout_s is None else {
        'lockstep_timeout_s': plant_lockstep_timeout_s}

    def on_status(m) -> None:
        if m.state == SafetyStatus.STATE_VENTED and m.fault_name and \
                (not trips or trips[-1] != m.message):
            trips.append(m.message)

    with tempfile.TemporaryDirectory() as logs, \
            sg.SyncGraph(subject, domain, Path(logs), plant_params=plant) as g:
        g.client.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diags.append,
                                          qos.EVENTS)
        g.client.node.create_subscription(SafetyStatus, topics.SAFETY_STATUS, on_status,
                                          TRANSITIONS)
        g.arm()
        g.teach(14.0)
        trips.clear()                        # only the replay counts
        g.set_mode('replay', sync=True)
        t0 = time.monotonic()
        done = 0.0
        while done < minutes * 60.0:
            chunk = min(30.0, minutes * 60.0 - done)
            start = g.now_s
            try:
                g.run(chunk)
            except RuntimeError as exc:      # the graph vented
                print(f'# soak: vented after {done + g.now_s - start:.1f} s of replay: '
                      f'{trips[-1] if trips else exc}', flush=True)
                time.sleep(1.0)
                g.arm()
                g.set_mode('replay', sync=True)
            done += g.now_s - start
            print(f'# soak: {done:.0f} s of replay, {len(trips)} trips, '
                  f'{(time.monotonic() - t0) / 60.0:.1f} min wall', flush=True)
        wall = time.monotonic() - t0
        time.sleep(1.0)                      # one more diagnostics message
    print(f'safety.soak_sim_min: {done / 60.0:.2f} min', flush=True)
    print(f'safety.soak_wall_min: {wall / 60.0:.1f} min', flush=True)
    print(f'safety.soak_false_trips: {len(trips)} count', flush=True)
    for msg in trips:
        print(f'# trip: {msg}', flush=True)
    if diags:
        for st in diags[-1].status:
            vals = {kv.key: kv.value for kv in st.values}
            if vals.get('peak_ratio', 'nan') != 'nan':
                name = st.name.replace('safety: ', '')
                print(f'safety.soak_peak.{name}: {float(vals["peak_ratio"]):.3f} ratio',
                      flush=True)
