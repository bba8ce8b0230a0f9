"""Composition without starting a node: graph files that extend another and put nodes into one
process, the container's command line and its refusals. (A composed graph running the loop
bit for bit: test_inprocess.py; a composed process's lifecycle: test_launcher.py.)"""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pam_pogo_common.launcher import load_graph
from pam_pogo_control.container import parse
from pam_pogo_core.errors import ConfigError


def test_the_composed_graph_is_graph_yaml_with_kinematics_and_controller_in_one_process():
    plain = load_graph('graph.yaml', domain_id=5)
    composed = load_graph('graph_composed.yaml', domain_id=5)
    assert list(composed.nodes) == list(plain.nodes)        # the bring-up order is kept
    for name, spec in plain.nodes.items():
        other = composed.nodes[name]
        assert (other.package, other.executable, other.params_files, other.params,
                other.realtime_priority) == (spec.package, spec.executable, spec.params_files,
                                             spec.params, spec.realtime_priority)
    assert composed.processes['loop'] == ['kinematics', 'controller']
    assert all(not spec.process for spec in plain.nodes.values())
    assert composed.process_of('kinematics') == composed.process_of('controller') == 'loop'
    assert composed.process_of('plant') == 'plant'


def test_a_composed_process_gets_each_nodes_files_and_overrides_by_node_name(tmp_path: Path):
    graph = load_graph('graph_composed.yaml', domain_id=5,
                       params={'controller': {'k_f': 120.0}, 'kinematics': {'x': 1}})
    try:
        cmd = graph.command(graph.nodes['controller'])
        assert cmd == graph.command(graph.nodes['kinematics'])     # one process
        assert cmd[0].endswith('/pam_pogo_control/container')
        assert cmd[1:4] == ['kinematics', 'controller', '--ros-args']
        assert '-p' not in cmd                 # a -p would reach both nodes
        files = [cmd[i + 1] for i, a in enumerate(cmd) if a == '--params-file']
        assert [Path(f).name for f in files[:2]] == ['kinematics.yaml', 'controller.yaml']
        overrides = yaml.safe_load(Path(files[-1]).read_text())
        assert overrides['controller']['ros__parameters'] == {'k_f': 120.0,
                                                               'use_sim_time': True}
        assert overrides['kinematics']['ros__parameters'] == {'x': 1, 'use_sim_time': True}
        plant = graph.command(graph.nodes['plant'])
        assert plant[1:4] == ['--ros-args', '-r', '__node:=plant']
    finally:
        graph.stop()
    assert not Path(files[-1]).exists()        # the generated file goes with the graph


def _write(path: Path, data: dict) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_extends_merges_node_entries_and_refuses_loops_and_bad_processes(tmp_path: Path):
    _write(tmp_path / 'a.yaml', {'time_mode': 'realtime', 'nodes': {
        'plant': {'package': 'pam_pogo_sim', 'executable': 'plant', 'params': ['plant.yaml']},
        'kinematics': {'package': 'pam_pogo_control', 'executable': 'kinematics'}}})
    b = _write(tmp_path / 'b.yaml', {'extends': 'a.yaml', 'ros_domain_id': 7, 'nodes': {
        'plant': {'process': 'both'}, 'kinematics': {'process': 'both'}}})
    graph = load_graph(b)
    assert graph.domain_id == 7 and graph.time_mode == 'realtime'
    assert graph.processes == {'both': ['plant', 'kinematics']}
    assert graph.nodes['plant'].params_files[0].name == 'plant.yaml'
    _write(tmp_path / 'a.yaml', {'extends': 'b.yaml', 'nodes': {}})
    with pytest.raises(ConfigError, match='loops back'):
        load_graph(b)
    bad = _write(tmp_path / 'c.yaml', {'nodes': {
        'plant': {'package': 'pam_pogo_sim', 'executable': 'plant', 'process': 3}}})
    with pytest.raises(ConfigError, match="node 'plant': process must be a name"):
        load_graph(bad)
    other = _write(tmp_path / 'd.yaml', {'nodes': {
        'mine': {'package': 'my_pkg', 'executable': 'mine', 'process': 'p'}}})
    with pytest.raises(ConfigError, match="'mine' cannot be composed"):
        load_graph(other)
    clash = _write(tmp_path / 'e.yaml', {'nodes': {
        'plant': {'package': 'pam_pogo_sim', 'executable': 'plant'},
        'kinematics': {'package': 'pam_pogo_control', 'executable': 'kinematics',
                       'process': 'plant'}}})
    with pytest.raises(ConfigError, match="process 'plant' is the name of another node"):
        load_graph(clash)


def test_the_container_refuses_unknown_repeated_or_no_nodes():
    assert parse(['container', 'kinematics', 'controller', '--ros-args', '-r',
                  'kinematics:__node:=k2']) == ['kinematics', 'controller']
    for argv, match in ((['container'], 'usage'), (['container', 'planner'], 'unknown node'),
                        (['container', 'plant', 'plant'], 'named twice'),
                        (['container', '--help'], 'usage')):
        with pytest.raises(ValueError, match=match):
            parse(argv)
