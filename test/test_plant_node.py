"""The simulated plant: MuJoCo model vs. the shared geometry, sensors (in-process), and the plant
node as its own process, driven in lockstep by a test client over DDS."""
from __future__ import annotations

import contextlib
import threading
import time

import mujoco
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock as ClockMsg
from std_srvs.srv import Trigger

from pam_pogo_common import qos
from pam_pogo_common.launcher import BringUpError, Graph, NodeSpec
from pam_pogo_core import topics
from pam_pogo_core.geometry import apex_points, load_geometry, pam_lengths
from pam_pogo_core.walker import BODY_AXES
from pam_pogo_msgs.msg import (CylinderStates, Footswitches, GroundTruth, Heartbeat,
                               ValveCommands, VentCommand)
from pam_pogo_sim.physics import PlantSettings, make_plant
from rostest_helpers import TestClient, set_params, wait_matched

Q = {name: i for i, name in enumerate(BODY_AXES)}
ATM = 101325.0


def _stamp_at_step(stamp, step: int) -> None:
    """Set ``stamp`` to the sim time of plant step ``step`` (2 ms a step)."""
    stamp.sec, stamp.nanosec = divmod(step * 2_000_000, 1_000_000_000)


@pytest.fixture(scope='module')
def geom():
    return load_geometry()


@pytest.fixture(scope='module')
def plant():
    return make_plant('subjects/UNI1.yaml', seed=0)


# -- the MuJoCo model against the geometry (in-process) ------------------------------------------

def test_tendon_lengths_equal_geometry(plant, geom):
    """PAM tendons == geometry.pam_lengths(pose) (tilt 0), POGO tendons == the planar cylinder
    laws, over random poses across the workspace and joint ranges."""
    ph = plant.physics
    rng = np.random.default_rng(1)
    worst = np.zeros(3)
    for _ in range(300):
        q = np.zeros(12)
        q[:3] = rng.uniform(-0.12, 0.12, 3)
        q[Q['rotation']] = rng.uniform(-geom.rotation_limit_rad, geom.rotation_limit_rad)
        q[Q['obliquity']] = rng.uniform(-geom.obliquity_limit_rad, geom.obliquity_limit_rad)
        for side in ('left', 'right'):
            q[Q[f'{side}_abduction']] = rng.uniform(*geom.hip_abduction_range_rad)
            q[Q[f'{side}_hip']] = rng.uniform(*geom.hip_flexion_range_rad)
            q[Q[f'{side}_knee']] = rng.uniform(*geom.knee_flexion_range_rad)
        ph.set_state(q, np.zeros(12))
        length = ph.ten_length
        worst[0] = max(worst[0], np.max(np.abs(length[:6] - pam_lengths(geom, q[:5]))))
        worst[1] = max(worst[1], abs(length[6] - geom.hip_cylinder.length(q[Q['left_hip']])),
                       abs(length[8] - geom.hip_cylinder.length(q[Q['right_hip']])))
        worst[2] = max(worst[2], abs(length[7] - geom.knee_cylinder.length(q[Q['left_knee']])),
                       abs(length[9] - geom.knee_cylinder.length(q[Q['right_knee']])))
        # Joint order gives Rz Rx Ry: the belt ball joints sit where the geometry says.
        sites = ph.data.site_xpos[[mujoco.mj_name2id(ph.model, mujoco.mjtObj.mjOBJ_SITE,
                                                     f'pam_apex{i}') for i in range(6)]]
        np.testing.assert_allclose(sites, apex_points(geom, q[:5]), atol=1e-12)
    assert np.all(worst < 1e-9), worst
    # Tilt is passive and invisible to the cylinders (ball joints on its axis).
    q = np.zeros(12)
    q[Q['tilt']] = 0.3
    ph.set_state(q, np.zeros(12))
    np.testing.assert_allclose(ph.ten_length[:6], pam_lengths(geom, np.zeros(5)), atol=1e-12)


def test_model_limits_come_from_geometry(plant, geom):
    m = plant.physics.model
    def jrange(name):
        return m.jnt_range[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)]
    np.testing.assert_allclose(jrange('rotation'), [-geom.rotation_limit_rad, geom.rotation_limit_rad])
    np.testing.assert_allclose(jrange('obliquity'),
                               [-geom.obliquity_limit_rad, geom.obliquity_limit_rad])
    np.testing.assert_allclose(jrange('left_knee'), geom.knee_flexion_range_rad)
    np.testing.assert_allclose(m.tendon_range[:6], [[geom.pam_cylinder.min_length_m,
                                                     geom.pam_cylinder.max_length_m]] * 6)
    assert plant.device_mass_kg == pytest.approx(6.0)


def test_cylinder_force_moves_the_pelvis_the_right_way(geom):
    """Extending the lateral cylinder of the left tripod (base at +y) pushes the belt to -y."""
    p = make_plant('subjects/UNI1.yaml', seed=0)
    zero = np.zeros(10)
    force = np.zeros(10)
    force[2] = 200.0
    y_free = []
    for _ in range(200):
        y_free.append(p.step(zero, zero).position[1])
    p2 = make_plant('subjects/UNI1.yaml', seed=0)
    y_pushed = [p2.step(zero, zero, ideal_force=force).position[1] for _ in range(200)]
    assert y_pushed[-1] < y_free[-1] - 0.005
    # The ground truth reports that generalized force (J^T f) on the lateral axis.
    jac = p2.physics.task_jacobian()
    np.testing.assert_allclose(p2.out.robot_task_force[:5] - 0.0, (jac.T @ p2.out.cylinder_force_n)[:5],
                               atol=1e-6)


def test_detached_robot_applies_no_force_and_reads_parked(geom):
    p = make_plant('subjects/UNI1.yaml', seed=0, settings=PlantSettings(robot_attached=False))
    zero = np.zeros(10)
    lengths = np.array([p.step(zero, zero).cylinder_length_true_m.copy() for _ in range(100)])
    np.testing.assert_allclose(lengths[:, :6], pam_lengths(geom, np.zeros(5))[None, :].repeat(100, 0))
    assert np.all(p.out.robot_task_force == 0.0) and p.out.robot_power_w == 0.0
    assert not p.out.robot_attached and not p.out.pogo_attached


def test_sensor_noise_and_quantization(geom):
    p = make_plant('subjects/UNI1.yaml', seed=3)
    zero = np.zeros(10)
    err, perr = [], []
    for _ in range(2000):
        out = p.step(zero, zero)
        err.append(out.length_m - out.cylinder_length_true_m)
        perr.append(out.pressure_a_pa - p.bank.p_a)
        codes = (out.length_m - geom.min_length_m) / p.sensors.length_step_m
        assert np.allclose(codes, np.round(codes), atol=1e-6)
    err, perr = np.array(err), np.array(perr)
    step = p.sensors.length_step_m[0]
    assert step == pytest.approx(0.30 / 4095)
    # 0.05 mm noise plus uniform quantization (step^2 / 12).
    expected = np.sqrt(5e-5 ** 2 + step ** 2 / 12)
    assert err[:, :6].std() == pytest.approx(expected, rel=0.1)
    assert perr.std() == pytest.approx(np.sqrt(300.0 ** 2 + p.sensors.pressure_step_pa ** 2 / 12),
                                       rel=0.1)
    assert abs(err.mean()) < 1e-5


def test_vented_plant_has_no_pneumatic_force(geom):
    p = make_plant('subjects/SCI2.yaml', seed=0)
    p.vented = False
    full = np.ones(10)
    for _ in range(100):
        p.step(full, -full)                        # pressurize: cap side to supply, rod side out
    assert np.all(p.out.pneumatic_force_n[:6] > 150.0)
    p.vented = True
    for _ in range(8):                             # the pelvis still moves fast here
        p.step(full, -full)
    assert np.all(np.abs(p.out.pneumatic_force_n) < 2.0)
    assert p.out.vented


# -- the plant node over DDS ----------------------------------------------------------------------

class LockstepDriver:
    """Test client acting as controller and safety node: answers every CylinderStates with a
    Heartbeat and a ValveCommands of the same step, computed from the sample only, so the whole
    run is a deterministic function of the plant's output."""

    endpoints: list

    def __init__(self, client: TestClient, lockstep: bool = True) -> None:
        node = client.node
        self.client = client
        self.lock = threading.Lock()
        self.samples: list[tuple] = []
        self.truth: list[tuple] = []
        self.feet: list[tuple] = []
        self.runs: dict[int, int] = {}       # step -> CylinderStates.missed_cycles
        self.received: dict[int, float] = {}  # step -> system time when its sample came [s]
        self.clock: list[int] = []
        self.heartbeat = False
        self.hold_at: int | None = None
        self.held: CylinderStates | None = None
        self.policy = self.closed_valves
        self._cmd = ValveCommands()
        self._hb = Heartbeat()
        self._hb.node = '/test_safety'
        self._cmd_pub = node.create_publisher(ValveCommands, topics.VALVE_COMMANDS, qos.LOOP)
        self._hb_pub = node.create_publisher(Heartbeat, topics.SAFETY_HEARTBEAT, qos.LOOP)
        self.vent_pub = node.create_publisher(VentCommand, topics.VENT, qos.LATCHED)
        self.endpoints = [
            self._cmd_pub, self._hb_pub, self.vent_pub,
            node.create_subscription(CylinderStates, topics.CYLINDER_STATES, self._on_states,
                                     qos.LOOP),
            node.create_subscription(GroundTruth, topics.GROUND_TRUTH, self._on_truth, qos.LOOP),
            node.create_subscription(Footswitches, topics.FOOTSWITCHES, self._on_feet, qos.LOOP)]
        if lockstep:
            self.endpoints.append(node.create_subscription(ClockMsg, topics.CLOCK,
                                                           self._on_clock, qos.LOOP))

    @staticmethod
    def closed_valves(msg: CylinderStates) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(10), np.zeros(10)

    @staticmethod
    def pressure_servo(msg: CylinderStates) -> tuple[np.ndarray, np.ndarray]:
        """Closed loop on the measured pressures: cap sides toward 250 kPa, rod sides toward a
        step-dependent target, so a divergence anywhere would grow."""
        k = int(msg.step)
        target_b = 1.5e5 + 5e4 * np.sin(2 * np.pi * k / 400.0 + np.arange(10))
        va = np.clip((2.5e5 - msg.pressure_a_pa) / 5e4, -1.0, 1.0)
        vb = np.clip((target_b - msg.pressure_b_pa) / 5e4, -1.0, 1.0)
        return va, vb

    def _on_states(self, msg: CylinderStates) -> None:
        with self.lock:
            self.samples.append((int(msg.step), msg.header.stamp.sec, msg.header.stamp.nanosec,
                                 msg.length_m.copy(), msg.pressure_a_pa.copy(),
                                 msg.pressure_b_pa.copy(), bool(msg.vented),
                                 float(msg.supply_pressure_pa)))
            self.runs[int(msg.step)] = int(msg.missed_cycles)
            self.received[int(msg.step)] = time.time()
            if self.hold_at is not None and msg.step >= self.hold_at:
                self.held = msg
                return
        self.answer(msg)

    def answer(self, msg: CylinderStates) -> None:
        if self.heartbeat:
            self._hb.step = msg.step
            self._hb.header.stamp = msg.header.stamp
            self._hb_pub.publish(self._hb)
        va, vb = self.policy(msg)
        self._cmd.step = msg.step
        self._cmd.header.stamp = msg.header.stamp
        self._cmd.valve_a = np.ascontiguousarray(va, dtype=float)
        self._cmd.valve_b = np.ascontiguousarray(vb, dtype=float)
        self._cmd_pub.publish(self._cmd)

    def beat(self, step: int) -> None:
        self._hb.step = step
        _stamp_at_step(self._hb.header.stamp, step)
        self._hb_pub.publish(self._hb)

    def release(self, then_hold: int | None = None) -> None:
        """Answer the held sample; ``then_hold``: stop again at that step (set before the
        plant can get there, so a hold is at an exact step however loaded the machine)."""
        with self.lock:
            held, self.held, self.hold_at = self.held, None, then_hold
        if held is not None:
            self.answer(held)

    def _on_truth(self, msg: GroundTruth) -> None:
        with self.lock:
            self.truth.append((int(msg.step), msg.position.copy(), float(msg.gait_phase),
                               float(msg.cadence_hz), msg.robot_task_force.copy(),
                               bool(msg.robot_attached)))

    def _on_feet(self, msg: Footswitches) -> None:
        with self.lock:
            self.feet.append((int(msg.step), bool(msg.left), bool(msg.right)))

    def _on_clock(self, msg: ClockMsg) -> None:
        with self.lock:
            self.clock.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    # -- helpers --
    def newest_step(self) -> int:
        with self.lock:
            return self.samples[-1][0] if self.samples else -1

    def run_until(self, step: int, timeout: float = 120.0) -> None:
        self.client.wait_for(lambda: self.newest_step() >= step, timeout, f'plant step {step}')

    def hold(self, step: int, timeout: float = 120.0) -> None:
        """Stop answering at ``step`` (the lockstep plant then waits there) and wait for it.
        Set while the plant is far from it, or ahead with ``release(then_hold=step)``."""
        with self.lock:
            self.hold_at = step
        self.client.wait_for(lambda: self.held is not None, timeout, f'plant at step {step}')
        assert int(self.held.step) == step, f'held at {self.held.step}, not {step}: set too late'

    def reset_vent(self) -> Trigger.Response:
        return self.client.call(Trigger, topics.PLANT_RESET_VENT, Trigger.Request(), timeout=30.0)

    def sample(self, step: int) -> tuple:
        with self.lock:
            for s in reversed(self.samples):
                if s[0] == step:
                    return s
        raise KeyError(step)


def _plant_graph(domain_id: int, tmp_path, **params) -> Graph:
    base = {'subject_file': 'subjects/SCI2.yaml', 'seed': 4, 'lockstep_timeout_s': 2.0,
            'lockstep_heartbeat_timeout_s': 2.0, 'footswitch_glitch_rate_hz': 0.5}
    base.update(params)
    return Graph([NodeSpec('plant', 'pam_pogo_sim', 'plant', params=base)],
                 domain_id=domain_id, time_mode='lockstep', log_dir=tmp_path)


@contextlib.contextmanager
def plant_up(graph: Graph, name: str):
    """The plant process configured, this test's driver matched to it, then activated: the
    driver sees every sample from the first."""
    graph.start()
    try:
        with TestClient(name, domain_id=graph.domain_id) as client:
            drv = LockstepDriver(client, lockstep=graph.time_mode == 'lockstep')
            graph.configure()
            wait_matched(client, drv.endpoints)
            graph.activate()
            yield graph, client, drv
    finally:
        graph.stop()


def _net_force(geom, sample) -> np.ndarray:
    _, _, _, _, pa, pb, _, _ = sample
    return pa * geom.area_a_m2 - pb * geom.area_b_m2 - ATM * (geom.area_a_m2 - geom.area_b_m2)


@pytest.mark.graph
def test_plant_node_lockstep_sensors_reset_vent_and_deadman(domain_id, tmp_path, geom):
    """Plant as its own process, lockstep-driven: 500 Hz of sim time with plausible values;
    reset refused without a heartbeat, accepted with one; a vent command zeroes the force; the
    dead-man vents when the heartbeat stops."""
    with plant_up(_plant_graph(domain_id, tmp_path), 'plant_test') as (graph, client, drv):
        drv.run_until(1, timeout=60.0)
        # Starts vented; no heartbeat yet: a reset is refused with the reason.
        refused = drv.reset_vent()
        assert not refused.success and 'heartbeat' in refused.message
        drv.heartbeat = True
        drv.hold(1000)                           # 2 s of sim time, vented
        assert all(s[6] for s in drv.samples)
        # Arm at a known step, then push with the cap sides and pull with the rod sides.
        armed = drv.reset_vent()
        assert armed.success, armed.message
        full = np.ones(10)
        drv.policy = lambda msg: (full, -full)
        drv.release(then_hold=1600)
        drv.run_until(1500)
        s = drv.sample(1500)
        assert not s[6]
        assert np.all(s[4] > 3.6e5)                    # cap sides near the 401 kPa supply
        assert np.all(_net_force(geom, s) > 150.0)
        # Vent command: relief valves open within a few steps, force gone.
        drv.hold(1600)
        drv.vent_pub.publish(VentCommand(vent=True, reason='test vent'))
        client.wait_for(lambda: 'vent command: test vent' in graph.log_tail('plant', 5), 30.0,
                        'the vent command')
        drv.release(then_hold=1700)
        drv.run_until(1610)
        assert drv.sample(1602)[6]
        s = drv.sample(1610)                       # within 10 steps (20 ms)
        assert np.all(np.abs(s[4] - ATM) < 3000.0) and np.all(np.abs(s[5] - ATM) < 3000.0)
        assert np.all(np.abs(_net_force(geom, s)) < 3.0)
        # A heartbeat counting one more vent command vents the plant by itself (the command on
        # /pam/vent may arrive later): the armed plant steps past that heartbeat only vented.
        drv.hold(1700)
        assert drv.reset_vent().success
        drv.release(then_hold=1760)
        drv.hold(1760)
        assert not drv.sample(1760)[6]
        drv._hb.vents += 1
        drv.release(then_hold=2000)
        drv.run_until(1770)
        assert drv.sample(1761)[6]
        # A numbered vent command applied first, a reset, then heartbeats still bringing the old
        # count (they were on their way, fc80): the count is the command's, already seen, and
        # the re-armed plant stays armed.
        drv.hold(2000)
        assert drv.reset_vent().success
        drv.release(then_hold=2050)
        drv.hold(2050)
        assert not drv.sample(2050)[6]
        numbered = VentCommand(vent=True, reason='numbered', number=drv._hb.vents + 1)
        _stamp_at_step(numbered.header.stamp, 2050)
        drv.vent_pub.publish(numbered)
        client.wait_for(lambda: 'VENTED at step 2050: vent command: numbered'
                        in graph.log_tail('plant', 5), 30.0, 'the numbered vent')
        assert drv.reset_vent().success
        drv._hb.vents += 1
        drv.release(then_hold=2080)
        drv.hold(2080)
        assert not any(drv.sample(k)[6] for k in range(2051, 2081))
        # The mirror: the heartbeat's count first (it vents), a reset, then the command it
        # counted arrives: applied already, the plant stays armed.
        drv._hb.vents += 1
        drv.release(then_hold=2090)
        drv.hold(2090)
        assert drv.sample(2081)[6]
        assert drv.reset_vent().success
        counted = VentCommand(vent=True, reason='counted', number=drv._hb.vents)
        _stamp_at_step(counted.header.stamp, 2080)
        drv.vent_pub.publish(counted)        # detected before the heartbeat that counted it
        client.wait_for(lambda: 'applied from the heartbeat already'
                        in graph.log_tail('plant', 5), 30.0, 'the late command')
        drv.release(then_hold=2120)
        drv.hold(2120)
        assert not any(drv.sample(k)[6] for k in range(2091, 2121))
        # Then the safety node "dies": the plant vents on its own. (Its heartbeats keep the
        # count already seen: no second vent.)
        drv.release(then_hold=2400)
        drv.run_until(2150)
        assert not drv.sample(2150)[6]
        drv.heartbeat = False
        drv.run_until(2300)
        assert drv.sample(2300)[6]
        # Stale and duplicate commands are ignored: the plant waits for its step.
        drv.hold(2400)
        stale = ValveCommands(step=2399)
        future = ValveCommands(step=2450)
        drv._cmd_pub.publish(stale)
        drv._cmd_pub.publish(future)
        time.sleep(1.0)
        assert drv.newest_step() == 2400
        # A missing command (controller dead): after lockstep_timeout_s the plant steps on with
        # the valves closed, so sim time keeps running.
        client.wait_for(lambda: drv.newest_step() >= 2401, 30.0, 'a step without a command')
        drv.release()
        drv.run_until(2450)
        assert graph.alive('plant')

    with drv.lock:
        steps = np.array([s[0] for s in drv.samples])
        stamps = np.array([s[1] * 1_000_000_000 + s[2] for s in drv.samples])
        lengths = np.array([s[3] for s in drv.samples])
        pressures = np.array([np.concatenate([s[4], s[5]]) for s in drv.samples])
        truth = list(drv.truth)
        feet = list(drv.feet)
        clock = np.array(drv.clock)
    # Every sample of the run from the first, once (re-publishes before the first command
    # aside), at 500 Hz.
    uniq, first = np.unique(steps, return_index=True)
    assert np.array_equal(uniq, np.arange(0, uniq[-1] + 1)) and uniq[-1] >= 2300
    np.testing.assert_array_equal(stamps[first], uniq * 2_000_000)
    assert np.all(np.isin(uniq[:-10] * 2_000_000, clock))   # (the newest may still be in flight)
    # Plausible sensor values: lengths inside the strokes, pressures between atmosphere and supply.
    assert np.all(lengths >= geom.min_length_m - 1e-9) and np.all(lengths <= geom.max_length_m + 1e-9)
    assert pressures.min() > 0.95 * ATM and pressures.max() < 4.2e5
    # Ground truth: the walker walks at about its cadence; the feet load ~60 % each.
    t_steps = np.array([t[0] for t in truth])
    phase = np.unwrap(2 * np.pi * np.array([t[2] for t in truth])) / (2 * np.pi)
    cadence = (phase[-1] - phase[0]) / ((t_steps[-1] - t_steps[0]) * 0.002)
    assert 0.75 < cadence < 1.0
    duty = np.mean([[f[1], f[2]] for f in feet], axis=0)
    assert np.all((duty > 0.5) & (duty < 0.7))
    pos = np.array([t[1] for t in truth])
    assert 0.03 < (pos[:, 1].max() - pos[:, 1].min()) / 2 < 0.07     # lateral amplitude [m]


@pytest.mark.graph
def test_a_step_without_its_command_waits_for_the_safety_heartbeat_like_one_with_it(
        domain_id, tmp_path):
    """Armed, the controller silent: the plant steps k with closed valves (a missed cycle) only
    once the safety node has judged sample k, so a slow safety node sees every sample of the
    run; with the safety node silent too, the dead-man vents (stepping on without the heartbeat,
    the plant had stayed armed with both nodes gone)."""
    # The plant waits 4 s for the command, then 4 s more for the heartbeat: the heartbeat sent
    # once the missed command is logged has 4 s to arrive, however this process is scheduled.
    graph = _plant_graph(domain_id, tmp_path, lockstep_timeout_s=4.0,
                         lockstep_heartbeat_timeout_s=4.0)
    with plant_up(graph, 'plant_missed') as (graph, client, drv):
        drv.heartbeat = True
        drv.hold(300, timeout=60.0)
        assert drv.reset_vent().success
        drv.release(then_hold=400)
        drv.hold(400)                     # armed; from here on nothing answers but beat()
        assert not drv.sample(400)[6]
        # No command for 400, its heartbeat late (after the command timeout, before the
        # dead-man's): step 400 is a missed cycle, taken when the heartbeat comes.
        client.wait_for(lambda: 'no valve command for step 400 within 4.0 s'
                        in graph.log_tail('plant', 5), 30.0, 'the missed command')
        assert drv.newest_step() == 400   # waiting for the heartbeat, not stepping on
        drv.beat(400)
        drv.run_until(401, timeout=30.0)
        s401 = drv.sample(401)
        assert not s401[6] and drv.runs[401] == 1
        # Neither a command nor a heartbeat for 401: the dead-man vents, then the plant steps.
        drv.run_until(402, timeout=30.0)
        assert drv.sample(402)[6] and drv.runs[402] == 2
        assert 'dead-man: no safety heartbeat for step >= 401' in graph.log_tail('plant', 20)


@pytest.mark.graph
def test_second_writer_of_a_command_stream_vents_the_plant_and_blocks_its_reset(domain_id,
                                                                               tmp_path):
    """The plant watches the writers of its command streams itself (valve commands, vent,
    safety heartbeat): armed, a second one vents it naming both; its reset is refused while
    it is there and accepted once it is gone."""
    with plant_up(_plant_graph(domain_id, tmp_path), 'plant_writers') as (graph, client, drv):
        drv.heartbeat = True
        drv.run_until(1, timeout=60.0)
        client.wait_for(lambda: drv.reset_vent().success, 60.0, 'the plant armed')
        drv.run_until(drv.newest_step() + 50)
        assert not drv.sample(drv.newest_step())[6]
        stray = client.node.create_publisher(Heartbeat, topics.SAFETY_HEARTBEAT, qos.LOOP)
        try:
            client.wait_for(lambda: drv.sample(drv.newest_step())[6], 60.0, 'the plant vented')
            log = graph.log_tail('plant', 50)
            assert f'{topics.SAFETY_HEARTBEAT} has 2 writers' in log, log
            refused = drv.reset_vent()
            assert not refused.success and 'has 2 writers' in refused.message, refused.message
        finally:
            client.node.destroy_publisher(stray)
        client.wait_for(lambda: drv.reset_vent().success, 60.0, 'the re-arm once it is gone')


def _scripted_run(domain_id: int, tmp_path) -> tuple[np.ndarray, ...]:
    graph = _plant_graph(domain_id, tmp_path, seed=9, subject_file='subjects/SCI4.yaml')
    with plant_up(graph, 'plant_determinism') as (graph, client, drv):
        drv.heartbeat = True
        drv.hold(300)
        assert drv.reset_vent().success
        drv.policy = LockstepDriver.pressure_servo
        drv.release(then_hold=1300)
        drv.hold(1300)
        client.wait_for(lambda: any(t[0] == 1300 for t in drv.truth), 30.0, 'truth of 1300')
    with drv.lock:
        keep = {}
        for s in drv.samples:
            if s[0] <= 1300:
                keep[s[0]] = s
        truth = {t[0]: t for t in drv.truth if t[0] <= 1300}
    # Matched before the plant was activated, the driver has every sample from step 0.
    steps = sorted(keep)
    assert steps == list(range(0, 1301))
    tsteps = sorted(truth)
    assert tsteps == steps
    return (np.array([keep[k][3] for k in steps]), np.array([keep[k][4] for k in steps]),
            np.array([keep[k][5] for k in steps]), np.array([truth[k][1] for k in tsteps]),
            np.array([truth[k][2] for k in tsteps]))


@pytest.mark.graph
def test_same_seed_same_lockstep_run_twice(domain_id, tmp_path):
    """Determinism under seed: the same lockstep run through the node, bit for bit."""
    first = _scripted_run(domain_id, tmp_path / 'a')
    second = _scripted_run(domain_id, tmp_path / 'b')
    for a, b in zip(first, second):
        assert a.shape == b.shape
        assert np.array_equal(a, b)
    # and the run did something: pressures were servoed off atmosphere
    assert first[1][-1].min() > 2.0e5


def _set_param(client, name, value):
    """Set one plant parameter; its SetParametersResult."""
    return set_params(client, 'plant', **{name: value})[0]


@pytest.mark.graph
def test_hold_at_step_holds_the_plant_without_timeouts_until_released(domain_id, tmp_path):
    """hold_at_step: the plant stops at that step with its command and heartbeat there, runs
    no wall-clock timeout while held (no dead-man vent, no closed-valve step), takes a reset
    while held, and steps on when the hold is moved on; set ahead, it stops there."""
    graph = _plant_graph(domain_id, tmp_path, lockstep_timeout_s=0.05,
                         lockstep_heartbeat_timeout_s=0.05, hold_at_step=1)
    with plant_up(graph, 'plant_hold') as (graph, client, drv):
        drv.heartbeat = True
        drv.run_until(1, timeout=60.0)
        time.sleep(1.0)                     # 20 lockstep timeouts
        assert drv.newest_step() == 1
        drv.beat(1)                         # (step 1 may have been answered before the flag)
        time.sleep(0.2)
        assert drv.reset_vent().success     # armed while held: heartbeat 1 is there
        time.sleep(0.3)                     # armed, held: the dead-man does not run
        # (The held plant's own timeouts were the point; the driver answering may be slow.)
        assert _set_param(client, 'lockstep_timeout_s', 2.0).successful
        assert _set_param(client, 'lockstep_heartbeat_timeout_s', 2.0).successful
        assert _set_param(client, 'hold_at_step', 200).successful
        drv.run_until(200)
        time.sleep(0.5)
        assert drv.newest_step() == 200
        assert not drv.sample(200)[6]       # not vented: no dead-man while held
        # /diagnostics says where the loop waits (the protocol driver names it when stuck).
        seen = {}
        client.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS,
            lambda m: seen.update({kv.key: kv.value for st in m.status for kv in st.values
                                   if st.name == 'plant: loop deadlines'}), qos.EVENTS)
        client.wait_for(lambda: seen.get('step') == '200', 10.0, 'the plant diagnostics')
        assert seen['waits_for'] == 'a release (held at step 200)', seen
        assert seen['hold_at_step'] == '200'
        # Set again to the step it is held at: that step's samples again, nothing steps (a
        # client that lost them asks so).
        def published_200() -> int:
            with drv.lock:
                return sum(1 for s in drv.samples if s[0] == 200)
        assert published_200() == 1
        assert _set_param(client, 'hold_at_step', 200).successful
        client.wait_for(lambda: published_200() == 2, 10.0, 'step 200 published again')
        time.sleep(0.3)
        assert drv.newest_step() == 200 and published_200() == 2
        bad = _set_param(client, 'hold_at_step', 1.5)
        assert not bad.successful
        assert _set_param(client, 'hold_at_step', -1).successful
        drv.run_until(400)
        assert not drv.sample(400)[6]
        with drv.lock:
            steps = [s[0] for s in drv.samples]
        assert sorted(set(steps))[:401] == list(range(401))
        assert 'dead-man' not in graph.log_tail('plant', 50)
        assert 'stepping with valves closed' not in graph.log_tail('plant', 50)


@pytest.mark.graph
def test_bad_parameters_are_refused(domain_id, tmp_path):
    with plant_up(_plant_graph(domain_id, tmp_path, robot_attached=True),
                  'plant_params') as (graph, client, drv):
        bad = _set_param(client, 'walker.trainer_assist', 1.5)
        assert not bad.successful and 'walker.trainer_assist' in bad.reason
        bad = _set_param(client, 'subject_file', 'subjects/nobody.yaml')
        assert not bad.successful and 'not found' in bad.reason
        bad = _set_param(client, 'pogo_attached', True)
        assert bad.successful
        bad = _set_param(client, 'robot_attached', False)
        assert not bad.successful and 'POGO' in bad.reason
        ok = _set_param(client, 'walker.cadence_scale', 1.15)
        assert ok.successful
        assert _set_param(client, 'walker.trainer_at_pelvis', False).successful   # condition E
        assert not _set_param(client, 'walker.trainer_at_pelvis', 0.5).successful  # a bool
        assert graph.alive('plant')


@pytest.mark.graph
def test_bad_subject_file_fails_configure_with_a_reason(domain_id, tmp_path):
    graph = _plant_graph(domain_id, tmp_path / 'managed', subject_file='subjects/nobody.yaml')
    graph.start()
    try:
        with pytest.raises(BringUpError, match='plant: configure failed: .*nobody.yaml'):
            graph.bring_up()
    finally:
        assert graph.stop() == {'plant': 0}
    # Started alone with autostart (as `ros2 run ... -p autostart:=true`): exits 2, says why.
    graph = _plant_graph(domain_id, tmp_path / 'alone', subject_file='subjects/nobody.yaml',
                         autostart=True)
    graph.start()
    deadline = time.monotonic() + 60
    dead = []
    while not dead and time.monotonic() < deadline:
        dead = graph.poll()
        time.sleep(0.1)
    graph.stop()
    assert dead and dead[0][1] == 2
    assert 'nobody.yaml' in graph.log_tail('plant', 20)


@pytest.mark.graph
def test_realtime_mode_keeps_the_wall_clock_schedule(domain_id, tmp_path, geom):
    """lockstep:=false: 500 Hz on the wall clock, every sample published, no /clock, the newest
    command applied whatever its step; the dead-man (plant clock) still vents."""
    graph = Graph([NodeSpec('plant', 'pam_pogo_sim', 'plant',
                            params={'subject_file': 'subjects/UNI3.yaml',
                                    'deadman_timeout_s': 0.5})],
                  domain_id=domain_id, time_mode='realtime', log_dir=tmp_path)
    with plant_up(graph, 'plant_rt') as (graph, client, drv):
        drv.heartbeat = True
        drv.run_until(200, timeout=60.0)
        t0, k0 = time.monotonic(), drv.newest_step()
        time.sleep(3.0)
        wall = time.monotonic() - t0
        # Sample stamps follow the wall clock (a machine too loaded for 500 Hz skips steps,
        # it does not slow time down): each sample came after its stamp, and as a rule soon
        # after (a late timer tick catches up 50 ms at most; this reader may be held up too).
        # How many of the steps a loaded machine still simulates is the benchmarks' business;
        # here the plant just keeps stepping.
        with drv.lock:
            latency = np.array([drv.received[s[0]] - (s[1] + s[2] * 1e-9)
                                for s in drv.samples if s[0] > k0])
        assert latency.min() > -0.005, latency.min()          # stamped after it was published
        assert np.median(latency) < 0.1, np.median(latency)
        assert (drv.newest_step() - k0) / wall > 50.0
        assert drv.reset_vent().success
        full = np.ones(10)
        drv.policy = lambda msg: (full, -full)
        k1 = drv.newest_step()
        drv.run_until(k1 + 300)
        s = drv.sample(drv.newest_step())
        assert not s[6] and np.all(s[4][:6] > 3.0e5)
        drv.heartbeat = False
        k2 = drv.newest_step()
        drv.run_until(k2 + 500)
        assert drv.sample(drv.newest_step())[6]
        # Deadlines: the driver silent for 100 steps; every sample after its last answer carries
        # the run of unanswered samples, which climbs with each step the plant takes.
        k3 = drv.newest_step()
        with drv.lock:
            drv.hold_at = k3 + 1
        client.wait_for(lambda: drv.newest_step() > k3 + 100, 30.0, '100 unanswered samples')
        k4 = drv.newest_step()
        drv.release()
        with drv.lock:
            silent = [drv.runs[k] for k in range(k3 + 1, k4 + 1) if k in drv.runs]
        assert max(silent) >= 0.9 * (k4 - k3) - 5, (k3, k4, max(silent))
        held = _set_param(client, 'hold_at_step', drv.newest_step() + 10)
        assert not held.successful and 'lockstep only' in held.reason
        assert graph.alive('plant')
    with drv.lock:
        steps = np.array([s[0] for s in drv.samples])
        stamps = np.array([s[1] * 1_000_000_000 + s[2] for s in drv.samples])
        assert not drv.clock
    # A slow reader may lose samples (keep-last QoS), but each sample carries its slot on the
    # 500 Hz wall schedule: 2 ms per step (more only where the plant skipped ahead).
    assert np.all(np.diff(steps) >= 1)
    per_step = np.diff(stamps) / np.diff(steps)
    assert np.median(per_step) == 2_000_000 and np.all(per_step >= 2_000_000)


def test_new_subject_and_seed_at_run_time(geom):
    """A new person steps on (subject_file at run time): time and device state go on."""
    from pam_pogo_core.walker import load_subject
    p = make_plant('subjects/UNI1.yaml', seed=0)
    zero = np.zeros(10)
    for _ in range(100):
        p.step(zero, zero)
    p.replace_subject(load_subject('subjects/SCI1.yaml'))
    assert p.k == 100 and p.subject.id == 'SCI1' and p.vented
    out = p.step(zero, zero)
    assert out.step == 101 and out.natural_cadence_hz == pytest.approx(0.80)
    # seed at run time restarts the one random stream: same new seed, same noise from there.
    def noise_after_reseed(seed):
        q = make_plant('subjects/UNI1.yaml', seed=0)
        for _ in range(50):
            q.step(zero, zero)
        q.reseed(seed)
        return np.array([q.step(zero, zero).length_m - q.out.cylinder_length_true_m
                         for _ in range(50)])
    assert np.array_equal(noise_after_reseed(7), noise_after_reseed(7))
    assert not np.array_equal(noise_after_reseed(7), noise_after_reseed(8))


def test_divergence_is_an_error_not_a_silent_reset():
    p = make_plant('subjects/UNI1.yaml', seed=0)
    p.physics.qvel[:] = 1e200
    with pytest.raises(RuntimeError, match='diverged'):
        p.step(np.zeros(10), np.zeros(10))
