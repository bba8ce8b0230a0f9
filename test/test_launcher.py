"""The project's launcher (`pam-pogo up`): graph descriptions, command lines, clean shutdown."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pam_pogo_common.launcher import BringUpError, Graph, NodeSpec, find_executable, load_graph
from pam_pogo_core import bag
from pam_pogo_core.errors import ConfigError
from pam_pogo_core.timing import SAMPLE_PERIOD_NS, stamp_ns

ROOT = Path(__file__).resolve().parents[1]


def test_full_graph_lists_every_node():
    graph = load_graph('graph.yaml', domain_id=7)
    assert set(graph.nodes) == {'plant', 'kinematics', 'controller', 'replay', 'safety',
                                'recorder'}
    assert graph.env()['ROS_DOMAIN_ID'] == '7'
    assert graph.env()['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'


def test_lockstep_command_lines():
    graph = load_graph('graph.yaml', domain_id=7, only=['plant', 'controller'],
                       params={'plant': {'seed': 3}})
    plant = graph.command(graph.nodes['plant'])
    ctrl = graph.command(graph.nodes['controller'])
    assert plant[0].endswith('lib/pam_pogo_sim/plant')
    assert 'lockstep:=true' in plant and 'seed:=3' in plant
    assert 'use_sim_time:=true' in ctrl
    assert '--params-file' in ctrl
    realtime = load_graph('graph.yaml', domain_id=7, only=['controller'], time_mode='realtime')
    assert 'use_sim_time:=false' in realtime.command(realtime.nodes['controller'])


@pytest.mark.parametrize('kwargs, match', [
    (dict(only=['nope']), 'no such nodes'),
    (dict(time_mode='fast'), 'time_mode'),
    (dict(domain_id=300), 'ros_domain_id'),
    (dict(domain_id=150), 'ros_domain_id'),
])
def test_bad_graph_requests_are_refused(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        load_graph('graph.yaml', **{'domain_id': 5, **kwargs})


def test_graph_file_errors(tmp_path):
    bad = tmp_path / 'g.yaml'
    bad.write_text(yaml.safe_dump({'nodes': {'plant': {'package': 'pam_pogo_sim'}}}))
    with pytest.raises(ConfigError, match='package and executable'):
        load_graph(bad)
    bad.write_text(yaml.safe_dump({'nodes': {'plant': {
        'package': 'pam_pogo_sim', 'executable': 'plant', 'params': ['missing.yaml']}}}))
    with pytest.raises(ConfigError, match='not found'):
        load_graph(bad)
    bad.write_text(yaml.safe_dump({'nodes': {'recorder': {
        'package': 'pam_pogo_control', 'executable': 'recorder', 'stop_first': 'yes'}}}))
    with pytest.raises(ConfigError, match="'recorder': stop_first must be true or false"):
        load_graph(bad)


@pytest.mark.parametrize('graph_file, expected', [
    ('graph.yaml', ['recorder', 'controller', 'safety', 'replay', 'kinematics', 'plant']),
    # The loop's process starts where kinematics is listed, with both.
    ('graph_composed.yaml', ['recorder', 'safety', 'replay', 'controller', 'kinematics',
                             'plant']),
])
def test_the_recorder_stops_first_then_the_reverse_bring_up_order(graph_file, expected):
    """The recorder closes its bag while the loop runs as it ran; then the rest in the
    reverse of the order their processes started: the plant, whose samples everyone waits
    for, last. A composed process is signalled once, at its first member."""
    graph = load_graph(graph_file, domain_id=7)
    procs = {}
    for process, members in graph.processes.items():      # as Graph.start fills it
        proc = object()
        for member in members:
            procs[member] = proc
    graph.procs = procs
    order = [name for name, _ in graph.stop_order()]
    assert order == expected
    assert len({id(p) for _, p in graph.stop_order()}) == len(graph.processes)


def test_unknown_executable_is_a_clear_error():
    with pytest.raises(ConfigError, match='not found on AMENT_PREFIX_PATH'):
        find_executable('pam_pogo_sim', 'no_such_node')


@pytest.mark.graph
def test_a_parameter_of_the_wrong_type_is_one_line_not_a_traceback(domain_id):
    """``ros2 run pam_pogo_control kinematics --ros-args -p activate_timeout_s:=45``: an
    integer for a double. rclpy refuses it while the node declares it; the node ends with
    status 2 and one line naming the parameter and the fix."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.run(
        [str(find_executable('pam_pogo_control', 'kinematics')), '--ros-args', '-p',
         'activate_timeout_s:=45'], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr, proc.stderr
    fatal = [line for line in proc.stderr.splitlines() if line.startswith('[FATAL]')]
    assert len(fatal) == 1 and "'activate_timeout_s'" in fatal[0], proc.stderr
    assert 'decimal point: 45.0, not 45' in fatal[0], proc.stderr


@pytest.mark.graph
def test_bad_parameter_fails_configure_naming_it_and_stops_the_rest(tmp_path, domain_id):
    graph = Graph([NodeSpec('plant', 'pam_pogo_sim', 'plant',
                            params={'subject_file': 'subjects/does_not_exist.yaml'}),
                   NodeSpec('kinematics', 'pam_pogo_control', 'kinematics')],
                  domain_id=domain_id, log_dir=tmp_path)
    graph.start()
    try:
        with pytest.raises(BringUpError, match='plant: configure failed: .*does_not_exist'):
            graph.bring_up()
        # The manager stopped at the failing node: the next one was never configured.
        assert graph.manager.get_state('kinematics') == 'unconfigured'
    finally:
        codes = graph.stop()
    assert codes == {'plant': 0, 'kinematics': 0}, codes
    assert 'does_not_exist' in graph.log_tail('plant', 50)


@pytest.mark.graph
def test_a_graph_on_a_domain_in_use_is_refused_and_the_running_one_is_left_alone(tmp_path,
                                                                                  domain_id):
    def kinematics(log_dir: Path) -> Graph:
        return Graph([NodeSpec('kinematics', 'pam_pogo_control', 'kinematics')],
                     domain_id=domain_id, log_dir=log_dir)

    first = kinematics(tmp_path / 'first')
    first.start()
    try:
        first.configure()
        second = kinematics(tmp_path / 'second')
        with pytest.raises(ConfigError, match=f'ROS_DOMAIN_ID {domain_id} has /kinematics '
                                              'running already.*--domain-id'):
            second.start()
        assert second.procs == {}, 'the refused graph started a process'
        # Its bring-up would have reached the first graph's node: still as its own left it.
        assert first.manager.get_state('kinematics') == 'inactive'
        assert first.alive('kinematics')
    finally:
        codes = first.stop()
    assert codes == {'kinematics': 0}, codes
    # A node that stopped cleanly has left the domain: the next graph on it starts.
    third = kinematics(tmp_path / 'third')
    third.start()
    try:
        third.configure()
    finally:
        assert third.stop() == {'kinematics': 0}


def _up(tmp_path, domain_id, *args):
    return subprocess.Popen(
        [str(ROOT / 'pam-pogo'), 'up', '--domain-id', str(domain_id), '--log-dir',
         str(tmp_path), *args],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)


@pytest.mark.graph
def test_node_whose_input_never_appears_fails_activate_naming_it(tmp_path, domain_id):
    """The controller's reference and the kinematics' cylinder states never come (no replay,
    no plant): the launcher reports the first node whose activation fails, with the missing
    stream, and stops every node cleanly."""
    proc = _up(tmp_path, domain_id, '--only', 'kinematics,controller',
               '--param', 'kinematics.activate_timeout_s=1.0')
    try:
        out, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, out
    assert 'bring-up failed: kinematics: activate failed' in out, out
    assert '/pam/cylinder_states: no publisher matched' in out, out
    assert 'graph ready' not in out
    assert 'stopped (kinematics=0, controller=0)' in out, out


@pytest.mark.graph
def test_the_ready_barrier_sees_a_loop_that_closed_before_it_was_asked(tmp_path, domain_id):
    """The plant held at step 1 (as `pam-pogo protocol` holds it) publishes step 1's clock
    once, as soon as the controller activates; a barrier asked a second later still sees the
    loop closed. Its /clock reader exists, and has matched the plant's writer, before the plant
    is activated: a reader created at the barrier missed that one clock (the protocol's
    bring-up then failed after 60 s: 'no /clock past step 0')."""
    graph = load_graph('graph.yaml', domain_id=domain_id, log_dir=tmp_path,
                       only=['plant', 'kinematics', 'controller', 'replay', 'safety'],
                       params={'plant': {'hold_at_step': 1}})
    graph.start()
    try:
        graph.configure()
        graph.activate()
        time.sleep(1.0)                 # the loop has closed, the plant is held at step 1
        graph.wait_ready(timeout_s=10.0)
    finally:
        codes = graph.stop()
    assert set(codes.values()) == {0}, codes
    assert 'stopped at step 1:' in graph.log_tail('plant', 5)


def _until_ready(proc) -> list[str]:
    """The launcher's output up to its verdict on the bring-up, which must be "ready"."""
    lines = []
    for line in proc.stdout:
        lines.append(line)
        if 'graph ready' in line or 'bring-up failed' in line:
            break
    assert lines and 'graph ready in' in lines[-1], ''.join(lines)
    return lines


@pytest.mark.graph
def test_pam_pogo_up_starts_and_stops_cleanly(tmp_path, domain_id):
    """`./pam-pogo up` with the plant alone: ready, runs, then Ctrl-C stops every node with
    status 0."""
    proc = _up(tmp_path, domain_id, '--graph', 'graph_plant.yaml')
    try:
        lines = _until_ready(proc)
        time.sleep(1.0)
        assert proc.poll() is None, ''.join(lines)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert 'plant=0' in out, out


@pytest.mark.graph
def test_ctrl_c_during_the_bring_up_stops_what_was_started(tmp_path, domain_id):
    """SIGINT while a node's activation waits for its inputs (none come): the bring-up is
    abandoned at its next wait, every node started is stopped on its own SIGINT, status 0."""
    proc = _up(tmp_path, domain_id, '--only', 'kinematics,controller',
               '--param', 'kinematics.activate_timeout_s=60.0')
    try:
        deadline = time.monotonic() + 60
        log = tmp_path / 'kinematics.log'
        while time.monotonic() < deadline and proc.poll() is None and not (
                log.exists() and 'kinematics configured' in log.read_text()):
            time.sleep(0.1)
        time.sleep(1.0)                 # the manager waits on the activation now
        assert proc.poll() is None
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert 'SIGINT during the bring-up: stopping what was started' in out, out
    assert 'graph ready' not in out and 'Traceback' not in out, out
    assert 'stopped (kinematics=0, controller=0)' in out, out
    assert proc.returncode == 0, out


@pytest.mark.graph
# Wall-clock bound on a recording graph: a second test file beside it writing its bags (the
# protocol tests write hundreds of MB) stalls the recorder's writes and fsyncs at its stop (a
# fresh clone: recorder 2.23 s; dd writing beside it: the whole stop 0.6-1.0 -> 1.2-1.9 s; with
# the recorder stopped first and one fsync less, 0.82-1.09 s: still the disk's, not ours).
@pytest.mark.solo
def test_full_graph_up_then_sigint_every_node_exits_0_within_2_s_and_the_bag_reads(
        tmp_path, domain_id):
    from rosbags.highlevel import AnyReader

    sessions = tmp_path / 'sessions'
    proc = _up(tmp_path / 'logs', domain_id, '--param', 'recorder.record_on_activate=true',
               '--param', f'recorder.output_root={sessions}', '--param', 'recorder.subject=UP')
    try:
        _until_ready(proc)
        time.sleep(2.0)
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    stopped = next(ln for ln in out.splitlines() if 'stopped (' in ln)
    codes = dict(kv.split('=') for kv in stopped.split('(', 1)[1].split(')')[0].split(', '))
    assert set(codes) == {'plant', 'kinematics', 'replay', 'safety', 'recorder', 'controller'}
    assert set(codes.values()) == {'0'}, stopped
    # Each node stopped on its SIGINT alone, within 2 s of it: the launcher names a node that
    # did not ("(slow: controller 2.31 s, kinematics needed SIGTERM)"). The whole stop, six
    # nodes one after the other, is reported.
    took = float(out.split('stop took ')[1].split(' s')[0])
    assert '(slow: ' not in out, out
    print(f'\npam-pogo up: stop took {took:.2f} s')
    bags = list(sessions.glob('UP_*'))
    assert len(bags) == 1, bags
    with AnyReader([bags[0]]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        steps: dict[str, set[int]] = {'/clock': set(), '/pam/cylinder_states': set()}
        wanted = [c for c in reader.connections if c.topic in steps]
        for conn, _, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.clock if conn.topic == '/clock' else msg.header.stamp
            steps[conn.topic].add(stamp_ns(stamp) // SAMPLE_PERIOD_NS)
    # The loop ran (lockstep: how many steps 2 s hold depends on the machine's load, not a
    # rate to assert) and the recorder kept every step's sample from the loop's start (it is
    # active, its subscriptions matched, before the controller starts the loop): each step
    # publishes its /clock and its cylinder states, the stop may cut between the two. Step
    # counts, not message counts: the plant re-publishes step 0 until the loop answers it, and
    # one subscription matching before the other takes one more of those copies.
    clock, states = (sorted(steps[t]) for t in ('/clock', '/pam/cylinder_states'))
    assert len(states) >= 10, counts
    for got in (clock, states):
        assert got[0] <= 1 and got == list(range(got[0], got[-1] + 1)), (got[:5], counts)
    assert abs(clock[-1] - states[-1]) <= 1, (clock[-3:], states[-3:])
    missed = json.loads(bag.read_metadata(bags[0])['custom_data']['missed_counts'])
    assert missed == {}, missed


def test_realtime_priorities_only_in_realtime_mode(tmp_path):
    realtime = load_graph('graph.yaml', domain_id=7, time_mode='realtime')
    lockstep = load_graph('graph.yaml', domain_id=7)
    for name in ('plant', 'kinematics', 'controller', 'replay', 'safety'):
        prio = realtime.nodes[name].realtime_priority
        assert prio > 0
        assert f'realtime_priority:={prio}' in realtime.command(realtime.nodes[name])
        assert not any('realtime_priority' in a for a in lockstep.command(lockstep.nodes[name]))
    # Safety above the loop, the recorder (disk writes) under the normal scheduler.
    assert realtime.nodes['safety'].realtime_priority > realtime.nodes['controller'].realtime_priority
    assert not any('realtime_priority' in a
                   for a in realtime.command(realtime.nodes['recorder']))
    for bad in (99, -1, 'high', True):
        f = tmp_path / 'g.yaml'
        f.write_text(yaml.safe_dump({'nodes': {'plant': {
            'package': 'pam_pogo_sim', 'executable': 'plant', 'realtime_priority': bad}}}))
        with pytest.raises(ConfigError, match='realtime_priority'):
            load_graph(f)


def _may_use_fifo() -> bool:
    import resource
    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= 30


def _policies(pid: int) -> set[int]:
    out = set()
    for tid in os.listdir(f'/proc/{pid}/task'):
        try:
            out.add(os.sched_getscheduler(int(tid)))
        except ProcessLookupError:
            pass
    return out


@pytest.mark.graph
@pytest.mark.parametrize('time_mode', ['realtime', 'lockstep'])
def test_node_runs_under_its_realtime_priority(tmp_path, domain_id, time_mode):
    """A node started with realtime_priority runs every thread under SCHED_FIFO in realtime
    mode; in lockstep it refuses (a flat-out loop at real-time priority would starve the
    machine) and says so; without the permission it says that and runs normally."""
    # The launcher passes graph.yaml's priority in realtime mode only; in lockstep it is given
    # by hand here, as a user of `ros2 run ... -p realtime_priority:=30` could.
    spec = NodeSpec('kinematics', 'pam_pogo_control', 'kinematics', realtime_priority=30,
                    params={'realtime_priority': 30} if time_mode == 'lockstep' else {})
    graph = Graph([spec], domain_id=domain_id, log_dir=tmp_path, time_mode=time_mode)
    fifo_expected = time_mode == 'realtime' and _may_use_fifo()
    graph.start()
    try:
        graph.configure()
        log = tmp_path / 'kinematics.log'
        deadline = time.monotonic() + 60
        text = ''
        while time.monotonic() < deadline and not ('SCHED_FIFO priority' in text
                                                   or 'realtime_priority 30' in text):
            time.sleep(0.1)
            text = log.read_text() if log.exists() else ''
        assert 'kinematics configured' in text, text
        policies = _policies(graph.procs['kinematics'].pid)
    finally:
        graph.stop()
    if fifo_expected:
        assert policies == {os.SCHED_FIFO}, policies
        assert 'SCHED_FIFO priority 30' in text
    else:
        assert os.SCHED_FIFO not in policies, policies
        reason = 'ignored: lockstep' if time_mode == 'lockstep' else 'no permission'
        assert reason in text, text


@pytest.mark.graph
def test_nodes_stop_when_their_launcher_is_killed(tmp_path, domain_id):
    """A launcher that dies without stopping its graph (SIGKILL here; an uncaught SIGTERM is the
    same) leaves no node behind: each reads end-of-file on the launcher's pipe and stops as on
    the SIGINT of a normal stop."""
    launcher = _launch_kinematics(tmp_path, domain_id, 'g.configure()\n', 'time.sleep(600)\n')
    node_pid = 0
    try:
        node_pid = int(launcher.stdout.readline())
        log = tmp_path / 'kinematics.log'
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and 'kinematics configured' not in (
                log.read_text() if log.exists() else ''):
            time.sleep(0.1)
        assert 'kinematics configured' in log.read_text()
        launcher.kill()
        launcher.wait(10)
        assert _gone_within(node_pid, 20.0), 'the node outlived its launcher'
    finally:
        if launcher.poll() is None:
            launcher.kill()
        if node_pid and _running(node_pid):
            os.kill(node_pid, signal.SIGKILL)


@pytest.mark.graph
def test_a_node_stops_when_its_launcher_died_before_the_node_was_up(tmp_path, domain_id):
    """The launcher dies the moment it has started the node, while the node is still importing,
    and its parent (this test) has not reaped it yet: the node still stops, by itself, within
    seconds. (A node that looked for its launcher by process id, as with PR_SET_PDEATHSIG,
    took the unreaped zombie for a live launcher that was not its parent and ran on for good.)"""
    launcher = _launch_kinematics(tmp_path, domain_id, '',
                                  'os.kill(os.getpid(), signal.SIGKILL)\n')
    node_pid = 0
    try:
        node_pid = int(launcher.stdout.readline())
        gone = _gone_within(node_pid, 30.0)
        assert _state(launcher.pid) == 'Z'      # not reaped: a zombie until wait()
        assert gone, 'the node outlived its launcher'
        log = (tmp_path / 'kinematics.log').read_text()
        assert 'the launcher that started this node is gone: stopping' in log, log
    finally:
        if node_pid and _running(node_pid):
            os.kill(node_pid, signal.SIGKILL)
        if launcher.poll() is None:
            launcher.kill()
        launcher.wait(10)


def _launch_kinematics(tmp_path: Path, domain_id: int, before: str,
                       after: str) -> subprocess.Popen:
    """A launcher process (its own session) that starts a graph of the kinematics node alone,
    runs ``before``, prints the node's pid on its stdout, then runs ``after``."""
    script = (
        'import os, signal, sys, time\n'
        'from pam_pogo_common.launcher import Graph, NodeSpec\n'
        f'g = Graph([NodeSpec("kinematics", "pam_pogo_control", "kinematics")], '
        f'domain_id={domain_id}, log_dir={str(tmp_path)!r})\n'
        'g.start()\n'
        + before +
        'print(g.procs["kinematics"].pid, flush=True)\n'
        + after)
    return subprocess.Popen([sys.executable, '-c', script], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)


def _gone_within(pid: int, timeout_s: float) -> bool:
    """Wait up to ``timeout_s`` for ``pid`` to stop running; True if it did."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and _running(pid):
        time.sleep(0.1)
    return not _running(pid)


def _state(pid: int) -> str | None:
    """The process state letter of ``pid`` (``Z``: a zombie), or None if there is none."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0]
    except FileNotFoundError:
        return None


def _running(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie (its parent is gone: init reaps it)."""
    return _state(pid) not in (None, 'Z')


@pytest.mark.graph
def test_autostart_brings_a_node_up_alone_and_waits_for_its_inputs(tmp_path, domain_id):
    """As `ros2 run ... -p autostart:=true`: the plant (no required input) becomes active by
    itself; the kinematics, with no plant, stays inactive and says what it waits for, then
    activates once the plant is there. `ros2 lifecycle get` is the GetState service."""
    from lifecycle_msgs.srv import GetState
    from rostest_helpers import TestClient
    kin = Graph([NodeSpec('kinematics', 'pam_pogo_control', 'kinematics',
                          params={'autostart': True, 'activate_timeout_s': 0.5})],
                domain_id=domain_id, log_dir=tmp_path / 'kin')
    plant = Graph([NodeSpec('plant', 'pam_pogo_sim', 'plant', params={'autostart': True})],
                  domain_id=domain_id, log_dir=tmp_path / 'plant')
    kin.start()
    try:
        with TestClient('lifecycle_get', domain_id=domain_id) as client:
            def state(name: str) -> str:
                return client.call(GetState, f'/{name}/get_state', GetState.Request(),
                                   timeout=30.0).current_state.label
            client.wait_for(lambda: 'still waiting for /pam/cylinder_states'
                            in kin.log_tail('kinematics', 20), 60.0, 'the autostart wait')
            assert state('kinematics') == 'inactive'
            plant.start()
            client.wait_for(lambda: state('plant') == 'active', 60.0, 'the plant active')
            client.wait_for(lambda: state('kinematics') == 'active', 60.0, 'kinematics active')
    finally:
        codes = {**plant.stop(), **kin.stop()}
    assert codes == {'plant': 0, 'kinematics': 0}, codes


def test_a_refused_transition_is_explained_by_the_node_log_when_rosout_is_late():
    """/rosout can trail a transition's answer on a loaded machine: the manager then names the
    refusal from the node's log (its newest error line), not 'see the log'."""
    from types import SimpleNamespace

    from pam_pogo_common.manager import LifecycleManager
    log = ('[INFO] [1.0] [safety]: configuring\n'
           '[ERROR] [1.1] [safety]: configure failed: old reason\n'
           '[ERROR] [2.0] [safety]: configure failed: watchdog_timeout_s must be in (0, 0.1] s\n'
           '[INFO] [2.1] [safety]: waiting')
    mgr = SimpleNamespace(_errors={}, _log_tail=lambda name: log)
    assert LifecycleManager._reason(mgr, 'safety', wait_s=0.0) == \
        'configure failed: watchdog_timeout_s must be in (0, 0.1] s'
    mgr._errors['safety'] = 'from rosout'
    assert LifecycleManager._reason(mgr, 'safety', wait_s=0.0) == 'from rosout'
    quiet = SimpleNamespace(_errors={}, _log_tail=lambda name: '[INFO] [1.0] [safety]: hello')
    reason = LifecycleManager._reason(quiet, 'safety', wait_s=0.0)
    assert 'logged no error' in reason and reason.endswith('hello')
