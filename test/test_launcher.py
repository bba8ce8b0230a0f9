"""The project's launcher (`pam-pogo up`): graph descriptions, command lines, clean shutdown."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from pam_pogo_common.launcher import Graph, NodeSpec, find_executable, load_graph
from pam_pogo_core.errors import ConfigError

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


def test_unknown_executable_is_a_clear_error():
    with pytest.raises(ConfigError, match='not found on AMENT_PREFIX_PATH'):
        find_executable('pam_pogo_sim', 'no_such_node')


def test_graph_reports_a_dead_node_and_stops_the_rest(tmp_path, domain_id):
    graph = Graph([NodeSpec('plant', 'pam_pogo_sim', 'plant',
                            params={'subject_file': 'subjects/does_not_exist.yaml'})],
                  domain_id=domain_id, log_dir=tmp_path)
    with graph:
        deadline = time.monotonic() + 60
        dead = []
        while not dead and time.monotonic() < deadline:
            dead = graph.poll()
            time.sleep(0.1)
    assert dead and dead[0][0] == 'plant' and dead[0][1] != 0
    assert 'does_not_exist' in graph.log_tail('plant', 50)


def test_pam_pogo_up_starts_and_stops_cleanly(tmp_path, domain_id):
    """`./pam-pogo up` with the plant alone: runs, then Ctrl-C stops every node with status 0."""
    proc = subprocess.Popen(
        [str(ROOT / 'pam-pogo'), 'up', '--graph', 'graph_plant.yaml', '--domain-id',
         str(domain_id), '--log-dir', str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        log = tmp_path / 'plant.log'
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (log.exists() and log.stat().st_size > 0):
            time.sleep(0.2)
        time.sleep(2.0)
        assert proc.poll() is None, proc.stdout.read()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 0, out
    assert 'plant=0' in out, out
