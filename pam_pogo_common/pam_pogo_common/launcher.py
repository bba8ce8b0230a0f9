"""Bring up the workcell graph: every node executable as its own process (or several nodes
composed in one, the graph file's ``process:``), then managed.

``ros2 launch`` is not available on every machine this runs on, so ``pam-pogo up`` (and the
tests) start the same executables ``ros2 run`` would, from a YAML description in ``config/``
(which nodes in bring-up order, their parameter files, lockstep or realtime, ROS domain). The
launcher is the graph's lifecycle manager (:mod:`pam_pogo_common.manager`): it configures and
activates the nodes in order and holds a ready barrier (:meth:`Graph.bring_up`); it watches
the processes, reports a node that dies, and stops them all with SIGINT.

Nodes given the same ``process`` name in the graph file run in one process, the container
of :mod:`pam_pogo_control.container` (``ros2 run pam_pogo_control container kinematics
controller``): names, parameters, topics, services and lifecycles unchanged, one executor.
The graph's parameter overrides of a composed node go into a parameters file keyed by its
name (a ``-p`` on the command line would reach every node of the process). A composed
node's process is every node's of it: it starts, dies, is killed and restarts with them.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from pam_pogo_common.manager import BringUpError, LifecycleManager
from pam_pogo_common.shm import clean_dead_segments
from pam_pogo_core.topics import LINKS
from pam_pogo_core.config import config_dir, load_yaml, resolve
from pam_pogo_core.errors import ConfigError

__all__ = ['BringUpError', 'Graph', 'NodeSpec', 'find_executable', 'load_graph']

TIME_MODES = ('lockstep', 'realtime')
LAUNCHER_PID_ENV = 'PAM_POGO_LAUNCHER_PID'   # which launcher started a process (for finding it)
LIFELINE_ENV = 'PAM_POGO_LIFELINE'   # "<fd>:<inode>" of the pipe read by node_main._stop_with_launcher
DISCOVERY_RANGES = ('LOCALHOST', 'SUBNET', 'OFF', 'SYSTEM_DEFAULT')
FASTDDS_PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
_LEASE_S = 3.0          # participant lease of config/fastdds.xml
# How long a new graph watches its domain for nodes already running there: longer than the
# participants' announcement period (1 s, config/fastdds.xml); measured: a running graph's six
# nodes all seen 0.8 s after the watcher's participant was created.
_DISCOVERY_WINDOW_S = 1.5
# The nodes a container can hold (pam_pogo_control.container): executable -> module:class.
COMPONENTS = {
    'plant': 'pam_pogo_sim.plant_node:PlantNode',
    'kinematics': 'pam_pogo_control.kinematics_node:KinematicsNode',
    'controller': 'pam_pogo_control.controller_node:ControllerNode',
    'replay': 'pam_pogo_control.replay_node:ReplayNode',
    'safety': 'pam_pogo_safety.safety_node:SafetyNode',
    'recorder': 'pam_pogo_control.recorder_node:RecorderNode',
}


@dataclass
class NodeSpec:
    """One node process: ``ros2 run <package> <executable>`` with parameter files."""

    name: str
    package: str
    executable: str
    params_files: list[Path] = field(default_factory=list)
    params: dict[str, Any] = field(default_factory=dict)
    realtime_priority: int = 0       # SCHED_FIFO priority in realtime mode (0: normal)
    process: str = ''                # nodes with the same name share a process ('': its own)
    stop_first: bool = False         # stopped before the reverse bring-up order (a recorder)

    def parameter_values(self) -> dict[str, Any]:
        """The parameters the node starts with, as ``--params-file`` and ``-p`` give them
        (files in order, the node's section or ``/**``, nested keys joined with dots; then the
        graph's overrides); what the node declares but neither sets keeps its default."""
        values: dict[str, Any] = {}

        def flatten(prefix: str, data: dict) -> None:
            for key, value in data.items():
                name = f'{prefix}{key}'
                if isinstance(value, dict):
                    flatten(f'{name}.', value)
                else:
                    values[name] = value
        for f in self.params_files:
            data = load_yaml(f)
            for section in ('/**', self.name, f'/{self.name}'):
                block = data.get(section)
                if isinstance(block, dict) and isinstance(block.get('ros__parameters'), dict):
                    flatten('', block['ros__parameters'])
        values.update(self.params)
        return values


def find_executable(package: str, executable: str) -> Path:
    """Locate ``lib/<package>/<executable>`` on AMENT_PREFIX_PATH, as ``ros2 run`` does.

    Raises:
        ConfigError: not found (the package is not built or not sourced).
    """
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if not prefix:
            continue
        candidate = Path(prefix) / 'lib' / package / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    raise ConfigError(f'executable {package}/{executable} not found on AMENT_PREFIX_PATH; '
                      'build the workspace (make test / make demo) and source setup.bash')


def _param_literal(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(_param_literal(v) for v in value) + ']'
    if isinstance(value, str):
        return value
    return repr(value)


class Graph:
    """A set of node processes sharing one ROS domain; a context manager."""

    def __init__(self, nodes: list[NodeSpec], *, domain_id: int,
                 discovery_range: str = 'LOCALHOST', time_mode: str = 'lockstep',
                 log_dir: Path | str | None = None, echo: bool = False) -> None:
        if time_mode not in TIME_MODES:
            raise ConfigError(f'time_mode must be one of {TIME_MODES}, got {time_mode!r}')
        if discovery_range not in DISCOVERY_RANGES:
            raise ConfigError(f'discovery_range must be one of {DISCOVERY_RANGES}')
        # 0..101 are safe on Linux; 215..232 also fit the DDS port formula (ROS 2 docs).
        if not (0 <= int(domain_id) <= 101 or 215 <= int(domain_id) <= 232):
            raise ConfigError(f'ros_domain_id must be in 0..101 or 215..232, got {domain_id}')
        names = [n.name for n in nodes]
        if len(set(names)) != len(names):
            raise ConfigError(f'duplicate node names in graph: {names}')
        self.nodes = {n.name: n for n in nodes}
        # Process name -> its nodes in graph order (a node of its own: its name).
        self.processes: dict[str, list[str]] = {}
        for n in nodes:
            key = n.process or n.name
            if n.process and n.process in self.nodes and n.process != n.name:
                raise ConfigError(f'node {n.name!r}: process {n.process!r} is the name of '
                                  'another node')
            self.processes.setdefault(key, []).append(n.name)
        self.domain_id = int(domain_id)
        self.discovery_range = discovery_range
        self.time_mode = time_mode
        self.log_dir = Path(log_dir) if log_dir else None
        self.echo = echo
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, Any] = {}
        self.reported_dead: set[str] = set()
        self._manager: LifecycleManager | None = None
        self._started_at = time.monotonic()
        self.ready_s: float | None = None
        self.stop_s = 0.0       # seconds the last stop() took, SIGINT to the last exit
        self.stop_times: dict[str, float] = {}
        self.escalated: dict[str, str] = {}
        self._params_dir: str | None = None
        self._lifeline: tuple[int, int] | None = None     # (read end, write end)

    def process_of(self, name: str) -> str:
        """The name of the process node ``name`` runs in (its own name if not composed)."""
        spec = self.nodes[name]
        return spec.process or spec.name

    # -- environment and command lines --
    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env['ROS_DOMAIN_ID'] = str(self.domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = self.discovery_range
        env['PYTHONUNBUFFERED'] = '1'
        # Marks the processes this launcher started (a test finds them by it). Each node also
        # gets the read end of this graph's lifeline pipe (start_node), and stops when it
        # reads end-of-file there: no graph outlives a launcher that was killed.
        env[LAUNCHER_PID_ENV] = str(os.getpid())
        # One BLAS thread per node: threaded BLAS on small matrices is much slower under load.
        env.setdefault('OPENBLAS_NUM_THREADS', '1')
        env.setdefault('OMP_NUM_THREADS', '1')
        env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
        # The workcell's DDS settings (a 3 s participant lease: config/fastdds.xml).
        env.setdefault(FASTDDS_PROFILES_ENV, str(config_dir() / 'fastdds.xml'))
        return env

    def _overrides(self, spec: NodeSpec) -> dict[str, Any]:
        """The graph's parameters of a node beyond its files (and the time mode's)."""
        params = dict(spec.params)
        if spec.package == 'pam_pogo_sim':
            params.setdefault('lockstep', self.time_mode == 'lockstep')
        else:
            params.setdefault('use_sim_time', self.time_mode == 'lockstep')
        if self.time_mode == 'realtime' and spec.realtime_priority > 0:
            params.setdefault('realtime_priority', spec.realtime_priority)
        return params

    def command(self, spec: NodeSpec) -> list[str]:
        """The command line of the process node ``spec`` runs in."""
        if spec.process:
            return self._container_command(spec.process)
        cmd = [str(find_executable(spec.package, spec.executable)), '--ros-args',
               '-r', f'__node:={spec.name}']
        for f in spec.params_files:
            cmd += ['--params-file', str(f)]
        for k, v in self._overrides(spec).items():
            cmd += ['-p', f'{k}:={_param_literal(v)}']
        return cmd

    def _container_command(self, process: str) -> list[str]:
        """The container holding ``process``'s nodes: each node's files (keyed by node name,
        so each reaches its own node), then one generated file of every node's overrides."""
        specs = [self.nodes[n] for n in self.processes[process]]
        cmd = [str(find_executable('pam_pogo_control', 'container'))]
        cmd += [s.executable for s in specs] + ['--ros-args']
        for s in specs:
            if s.name != s.executable:
                cmd += ['-r', f'{s.executable}:__node:={s.name}']
        for s in specs:
            for f in s.params_files:
                cmd += ['--params-file', str(f)]
        if self._params_dir is None:
            self._params_dir = tempfile.mkdtemp(prefix='pam_pogo_graph_')
        path = Path(self._params_dir) / f'{process}.yaml'
        path.write_text(yaml.safe_dump(
            {s.name: {'ros__parameters': self._overrides(s)} for s in specs}))
        return cmd + ['--params-file', str(path)]

    def _lifeline_read_end(self) -> int:
        """The read end of the pipe every node of this graph inherits (made at the first start).

        Only this process holds the write end (not inheritable: no program it starts gets it;
        a child it forks without exec, as multiprocessing's fork start method does, holds a
        copy while that child lives), so a node reads end-of-file there the moment the launcher is gone, however it went (SIGKILL,
        a crash, an exit that skipped :meth:`stop`) and however early: a node still importing
        when the launcher died sees it at once when it starts watching
        (``node_main._stop_with_launcher``). What the kernel's ``PR_SET_PDEATHSIG`` did before
        could not: the link was made only once the node's own code ran, and a launcher that
        died before that, not yet reaped by its parent, looked alive to the node (measured:
        such a node ran on for good)."""
        if self._lifeline is None:
            self._lifeline = os.pipe()
        return self._lifeline[0]

    def _close_lifeline(self) -> None:
        """Close the pipe (after a stop: a node that somehow outlived it reads end-of-file)."""
        if self._lifeline is not None:
            for fd in self._lifeline:
                os.close(fd)
            self._lifeline = None

    # -- lifecycle --
    def start(self, names: list[str] | None = None) -> None:
        """Start the node processes (unconfigured until :meth:`bring_up`)."""
        self._started_at = time.monotonic()
        names = names or list(self.nodes)
        if not self.procs:                # the graph's first processes
            self._check_domain_free(names)
        for name in names:
            if not self.alive(name):      # a composed node's process may be up already
                self.start_node(name)

    def _check_domain_free(self, names: list[str]) -> None:
        """Refuse to start nodes whose names run on this domain already: two graphs on one
        domain answer each other's lifecycle and service requests (a second session's
        bring-up configured the first's nodes, and was refused by them as already active)
        and write each other's command streams."""
        running = self.manager.running_already(names, _DISCOVERY_WINDOW_S, _LEASE_S + 1.0)
        if running:
            self._manager.close()       # nothing of this graph is left running
            self._manager = None
            raise ConfigError(
                f'ROS_DOMAIN_ID {self.domain_id} has {", ".join("/" + n for n in running)} '
                f'running already (another graph: a `pam-pogo up` or protocol, or `ros2 run`): '
                f'stop it, or start this graph on another domain (--domain-id N)')

    def start_node(self, name: str) -> None:
        """Start one node's process (a composed node's: with the other nodes of it). A node
        started again after its process died first waits for the dead one to leave the graph
        (its DDS lease): until then its endpoints would answer for the new one (service
        requests lost, a second writer on its topics)."""
        spec = self.nodes[name]
        process = self.process_of(name)
        members = self.processes[process]
        old = self.procs.get(name)
        if old is not None:
            if old.poll() is None:
                raise ConfigError(f'node {name} is running already')
            for member in members:
                if not self.manager.wait_gone(member, _LEASE_S + 5.0):
                    raise ConfigError(f'node {member}: the dead process is still in the graph '
                                      f'after {_LEASE_S + 5.0:.0f} s')
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            out = open(self.log_dir / f'{process}.log', 'ab')
            self._logs[process] = out
        else:
            out = None if self.echo else subprocess.DEVNULL
        env = self.env()
        lifeline = self._lifeline_read_end()
        env[LIFELINE_ENV] = f'{lifeline}:{os.fstat(lifeline).st_ino}'
        proc = subprocess.Popen(
            self.command(spec), env=env, stdout=out, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL, start_new_session=True, pass_fds=(lifeline,))
        for member in members:
            self.procs[member] = proc
            self.reported_dead.discard(member)

    # -- lifecycle management --
    @property
    def manager(self) -> LifecycleManager:
        """The graph's lifecycle manager (a node of its own, created on first use)."""
        if self._manager is None:
            self._manager = LifecycleManager(self.domain_id, list(self.nodes), alive=self.alive,
                                             log_tail=lambda n: self.log_tail(n, 30))
        return self._manager

    def configure(self, names: list[str] | None = None, timeout_s: float = 60.0) -> None:
        """Configure the nodes (all, in graph order); BringUpError names a failure."""
        mgr = self.manager
        if self._closes_lockstep_loop():
            mgr.watch_clock()           # the barrier's reader, matched before the plant steps
        for name in names or list(self.nodes):
            mgr.configure_one(name, timeout_s)

    def activate(self, names: list[str] | None = None, timeout_s: float = 60.0) -> None:
        """Activate the nodes in graph order; each waits (bounded) for its inputs."""
        mgr = self.manager
        for name in names or list(self.nodes):
            if name == 'plant' and self._closes_lockstep_loop():
                mgr.wait_clock_matched(timeout_s)
            mgr.change_state(name, 'activate', timeout_s)

    def _closes_lockstep_loop(self) -> bool:
        """In lockstep with a plant and a controller: the ready barrier waits for the loop
        to close (``/clock`` past step 0)."""
        return self.time_mode == 'lockstep' and 'plant' in self.nodes and \
            'controller' in self.nodes

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        """The ready barrier: every node active, every link between them seen, and in
        lockstep the loop closed (the plant stepped)."""
        links = [ln for ln in LINKS if ln[1] in self.nodes and ln[2] in self.nodes
                 and not self._unwatched(ln)]
        self.manager.wait_ready(links, lockstep=self._closes_lockstep_loop(),
                                timeout_s=timeout_s)

    def _unwatched(self, link: tuple[str, str, str]) -> bool:
        """A safety link the safety node does not subscribe: its ``watched_streams`` (given
        in the graph's parameters) leaves the stream out."""
        topic, _, sub = link
        spec = self.nodes.get(sub)
        watched = spec.params.get('watched_streams') if spec is not None else None
        return sub == 'safety' and watched is not None and \
            topic.rsplit('/', 1)[-1] not in watched

    def bring_up(self, timeout_s: float = 60.0) -> float:
        """Configure and activate every node in order, then hold the ready barrier.

        Returns the seconds it took since the processes were started. Raises BringUpError
        naming the node, the transition and the reason.
        """
        self.configure(timeout_s=timeout_s)
        self.activate(timeout_s=timeout_s)
        self.wait_ready(timeout_s)
        self.ready_s = time.monotonic() - self._started_at
        return self.ready_s

    def poll(self) -> list[tuple[str, int]]:
        """Return (name, exit code) of nodes that died since the last poll."""
        dead = []
        for name, proc in self.procs.items():
            rc = proc.poll()
            if rc is not None and name not in self.reported_dead:
                self.reported_dead.add(name)
                dead.append((name, rc))
        return dead

    def alive(self, name: str) -> bool:
        proc = self.procs.get(name)
        return proc is not None and proc.poll() is None

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one node's process group (fault injection in tests; a composed
        node's process holds the other nodes of it too)."""
        proc = self.procs[name]
        if proc.poll() is None:
            os.killpg(proc.pid, sig)

    def log_tail(self, name: str, lines: int = 20) -> str:
        if self.log_dir is None:
            return ''
        path = self.log_dir / f'{self.process_of(name) if name in self.nodes else name}.log'
        if not path.exists():
            return ''
        return '\n'.join(path.read_text(errors='replace').splitlines()[-lines:])

    def stop(self, timeout: float = 8.0) -> dict[str, int]:
        """Stop the nodes one at a time, in the reverse of the bring-up order, each with SIGINT
        (it does its own cleanup and exits within 2 s), escalating to SIGTERM and SIGKILL
        only for a node that does not (a defect: :attr:`escalated` and the exit codes say so).
        Nodes marked ``stop_first`` go before the others: the recorder closes its bag while
        the loop still runs as it ran, instead of recording the plant's steps without a
        controller (on the safety heartbeat) while its final drain and fsyncs wait.

        One at a time, as nav2's lifecycle manager shuts a graph down: a Fast DDS participant
        being destroyed while it processes another participant's departure can deadlock
        (measured: 1 node in about 300 stopped together hung in ``set_listener`` under
        ``rmw_destroy_node``; docs/ARCHITECTURE.md, "Stopping"). The manager's node leaves last.

        Sets :attr:`stop_s` (first SIGINT to the last exit) and :attr:`stop_times` (per node,
        from its own SIGINT).
        """
        t0 = time.monotonic()
        self.stop_times = {}
        self.escalated = {}
        for name, p in self.stop_order():
            if p.poll() is not None:
                continue
            t_node = time.monotonic()
            for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0),
                              (signal.SIGKILL, 3.0)):
                if sig != signal.SIGINT:
                    self.escalated[name] = signal.Signals(sig).name
                try:
                    if sig == signal.SIGTERM:
                        os.killpg(p.pid, signal.SIGUSR1)    # its stacks into its log first
                        time.sleep(0.2)
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
                try:
                    p.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    continue
            self.stop_times[name] = time.monotonic() - t_node
        if self._manager is not None:
            self._manager.close()
            self._manager = None
        if self._params_dir is not None:
            shutil.rmtree(self._params_dir, ignore_errors=True)
            self._params_dir = None
        self.stop_s = time.monotonic() - t0
        codes = {name: p.returncode for name, p in self.procs.items()}
        if any(c is not None and c < 0 for c in codes.values()):
            clean_dead_segments(min_age_s=0.0)   # a killed node left its DDS segments behind
        for f in self._logs.values():
            f.close()
        self._logs.clear()
        self._close_lifeline()
        return codes

    def stop_order(self) -> list[tuple[str, subprocess.Popen]]:
        """``(node, its process)`` in the order :meth:`stop` signals them (the members of a
        composed process after the first are passed over: it is gone then)."""
        last_first = list(reversed(self.procs.items()))     # node name -> its process
        marked = [(n, p) for n, p in last_first if n in self.nodes and self.nodes[n].stop_first]
        return marked + [entry for entry in last_first if entry not in marked]

    def stop_report(self) -> str:
        """The nodes that stopped slowly (over 2 s) or needed another signal, or ''."""
        slow = [f'{n} {t:.2f} s' for n, t in self.stop_times.items() if t > 2.0]
        slow += [f'{n} needed {sig}' for n, sig in self.escalated.items()]
        return ', '.join(slow)

    def __enter__(self) -> 'Graph':
        self.start()
        try:
            self.bring_up()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def load_graph(path: Path | str = 'graph.yaml', *, domain_id: int | None = None,
               time_mode: str | None = None, discovery_range: str | None = None,
               only: list[str] | None = None, params: dict[str, dict[str, Any]] | None = None,
               log_dir: Path | str | None = None, echo: bool = False) -> Graph:
    """Build a :class:`Graph` from a YAML description; keyword arguments override the file.

    A file may ``extends:`` another graph file: its keys replace the other's, and each of its
    ``nodes`` entries is merged into the other's entry of that node (the order stays the
    other's; a node the other lacks comes last).

    Raises:
        ConfigError: unknown keys, missing nodes, bad values.
    """
    data = _graph_data(path, ())
    nodes_data = data.get('nodes')
    if not isinstance(nodes_data, dict) or not nodes_data:
        raise ConfigError(f'{path}: needs a non-empty "nodes" mapping')
    specs = []
    for name, nd in nodes_data.items():
        if only is not None and name not in only:
            continue
        if not isinstance(nd, dict) or 'package' not in nd or 'executable' not in nd:
            raise ConfigError(f'{path}: node {name!r} needs package and executable')
        files = [resolve(f) for f in nd.get('params', [])]
        for f in files:
            if not f.is_file():
                raise ConfigError(f'{path}: node {name!r}: parameters file {f} not found')
        node_params = dict(nd.get('parameters', {}) or {})
        node_params.update((params or {}).get(name, {}))
        prio = nd.get('realtime_priority', 0)
        if isinstance(prio, bool) or not isinstance(prio, int) or not 0 <= prio <= 98:
            raise ConfigError(f'{path}: node {name!r}: realtime_priority must be an integer in '
                              f'0..98, got {prio!r}')
        process = nd.get('process', '')
        if not isinstance(process, str):
            raise ConfigError(f'{path}: node {name!r}: process must be a name, got {process!r}')
        if process and nd['executable'] not in COMPONENTS:
            raise ConfigError(f'{path}: node {name!r}: {nd["executable"]!r} cannot be '
                              f'composed (one of {", ".join(COMPONENTS)})')
        stop_first = nd.get('stop_first', False)
        if not isinstance(stop_first, bool):
            raise ConfigError(f'{path}: node {name!r}: stop_first must be true or false, got '
                              f'{stop_first!r}')
        specs.append(NodeSpec(name, nd['package'], nd['executable'], files, node_params, prio,
                              process, stop_first))
    if only is not None:
        missing = set(only) - {s.name for s in specs}
        if missing:
            raise ConfigError(f'{path}: no such nodes {sorted(missing)}')
    return Graph(specs,
                 domain_id=data.get('ros_domain_id', 42) if domain_id is None else domain_id,
                 discovery_range=discovery_range or data.get('discovery_range', 'LOCALHOST'),
                 time_mode=time_mode or data.get('time_mode', 'lockstep'),
                 log_dir=log_dir, echo=echo)


def _graph_data(path: Path | str, seen: tuple[Path, ...]) -> dict[str, Any]:
    """A graph file's mapping with its ``extends:`` chain merged in."""
    where = resolve(path)
    if where.resolve() in seen:
        raise ConfigError(f'{path}: "extends" loops back to {where}')
    data = load_yaml(where)
    base_name = data.pop('extends', None)
    if base_name is None:
        return data
    if not isinstance(base_name, str):
        raise ConfigError(f'{path}: extends must name a graph file, got {base_name!r}')
    sibling = where.parent / base_name
    base = _graph_data(sibling if sibling.is_file() else base_name, seen + (where.resolve(),))
    nodes = {name: dict(nd) if isinstance(nd, dict) else nd
             for name, nd in (base.get('nodes') or {}).items()}
    own = data.pop('nodes', None) or {}
    if not isinstance(own, dict):
        raise ConfigError(f'{path}: "nodes" must be a mapping')
    for name, nd in own.items():
        if not isinstance(nd, dict):
            raise ConfigError(f'{path}: node {name!r} must be a mapping')
        merged = nodes.get(name) if isinstance(nodes.get(name), dict) else {}
        nodes[name] = {**merged, **nd}
    return {**base, **data, 'nodes': nodes}


def default_graph_file() -> Path:
    return config_dir() / 'graph.yaml'


def print_err(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
