"""The Jazzy ``main()`` shared by every node executable."""
from __future__ import annotations

import faulthandler
import gc
import os
import re
import signal
import stat
import sys
import threading
import time
import traceback
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node

from pam_pogo_common.client import InvalidHandle
from pam_pogo_common.executor import LeanExecutor
from pam_pogo_common.launcher import LIFELINE_ENV
from pam_pogo_common.lifecycle import SUCCESS, ManagedNode
from pam_pogo_common.realtime import PARAM as REALTIME_PARAM
from pam_pogo_common.realtime import apply_realtime_priority, set_process_fifo
from pam_pogo_common.stop_signals import STOP_SIGNALS

EXECUTOR_ENV = 'PAM_POGO_EXECUTOR'   # lean (default), rclpy or events: for measuring them
SHUTDOWN_GRACE_S = 1.5     # a stop must take under 2 s: a spin stuck this long is ended


class _ShutdownWatchdog:
    """Ends a process whose shutdown is stuck, after printing every thread's stack.

    Armed when the stop is requested (SIGINT/SIGTERM, :class:`_SignalStop`) and again for the
    middleware teardown after the node is destroyed. The node's own
    cleanup (``destroy_node``: the recorder closes its bag there) is never cut short. A spin
    that has not returned ``grace_s`` after the request exits with status 1; a teardown
    (``rclpy.try_shutdown``, the DDS participant) stuck after everything of ours is done exits
    with 0, since nothing is lost. Either way the stacks in the log say where it hung.
    """

    def __init__(self, grace_s: float = SHUTDOWN_GRACE_S) -> None:
        self.grace_s = grace_s
        self._stage = 'spin'
        self._armed_stage: str | None = None
        self._generation = 0
        self._lock = threading.Lock()

    def arm(self, stage: str) -> None:
        """Start the clock for ``stage``; ``'spin'`` only while spinning, and only once."""
        with self._lock:
            if stage == 'spin' and (self._stage != 'spin' or self._armed_stage == 'spin'):
                return
            self._stage = self._armed_stage = stage
            self._generation += 1
            gen = self._generation
        threading.Thread(target=self._expire, args=(gen, stage), daemon=True,
                         name=f'shutdown-watchdog-{stage}').start()

    def disarm(self, stage: str) -> None:
        """Enter ``stage`` with no clock running."""
        with self._lock:
            self._stage = stage
            self._armed_stage = None
            self._generation += 1

    def _expire(self, gen: int, stage: str) -> None:
        time.sleep(self.grace_s)
        with self._lock:
            if gen != self._generation:
                return
        code = 1 if stage == 'spin' else 0
        sys.stderr.write(f'[ERROR] shutdown stuck for {self.grace_s:.0f} s in {stage}; '
                         f'stacks of every thread follow; exiting with status {code}\n')
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(code)


def _stop_with_launcher() -> None:
    """Stop (the SIGINT of a normal stop) when the launcher that started this node is gone.

    The launcher (:mod:`pam_pogo_common.launcher`) starts each node in its own session, so a
    terminal's Ctrl-C reaches only the launcher, which stops the graph. If the launcher dies
    without doing so (SIGKILL, or SIGTERM to a script that does not catch it) the nodes would
    run on, spinning. So each node inherits the read end of a pipe whose write end only the
    launcher holds (``LIFELINE_ENV``: its descriptor and inode), and a thread of ours reads it:
    end-of-file means the launcher is gone, and the thread sends this process the SIGINT of a
    normal stop (the recorder still closes its bag). Called after :class:`_SignalStop`, so the
    signal is taken by its thread; a launcher that died while this node was still importing
    is seen at once. A node started by ``ros2 run`` or ``ros2 launch`` has no such pipe, nor
    has a process started by one of ours that inherited the environment (the descriptor is
    not passed on, and one that is not the same pipe is left alone).
    """
    fd_text, _, inode = os.environ.get(LIFELINE_ENV, '').partition(':')
    if not (fd_text.isdigit() and inode.isdigit()):
        return
    fd = int(fd_text)
    try:
        info = os.fstat(fd)
    except OSError:
        return
    if not stat.S_ISFIFO(info.st_mode) or info.st_ino != int(inode):
        return
    os.set_inheritable(fd, False)
    threading.Thread(target=_watch_lifeline, args=(fd,), daemon=True,
                     name='launcher-lifeline').start()


def _watch_lifeline(fd: int) -> None:
    """Read the launcher's pipe until end-of-file (nobody writes to it), then stop."""
    try:
        while os.read(fd, 64):
            pass
    except OSError:
        return
    sys.stderr.write('[WARN] the launcher that started this node is gone: stopping\n')
    sys.stderr.flush()
    os.kill(os.getpid(), signal.SIGINT)


class _SignalStop:
    """SIGINT and SIGTERM, taken by a thread of ours, end the spin at a defined point.

    Measured here (tools/graph-cycles, 80 start/stop cycles of the graph): with rclpy's own
    handling, 2-9 % of the nodes ignored the SIGINT of a normal stop. The stuck process had
    its main thread in ``rcl_wait`` and rclpy's deferred signal thread idle in ``sem_wait``
    (gdb): the wake-up never came, until the launcher's SIGTERM seconds later. Python's own
    SIGINT handler, under rclpy's, adds a KeyboardInterrupt raised at whatever bytecode runs
    next: in a callback half-way through its work, or inside a pybind11 call, where it came
    out as a RuntimeError ("Unable to convert call argument '0' to Python object") and an
    exit status of 1.

    So both signals are blocked in every thread (set before ``rclpy.init``, inherited by the
    DDS and rclpy threads created after it; rclpy installs no handlers), and one thread waits
    for them with ``sigwait``: it sets :attr:`requested` and triggers a guard condition that
    wakes the executor. The node's own cleanup then runs with the context still valid, and
    rclpy is shut down after it.
    """

    def __init__(self) -> None:
        self.requested = threading.Event()
        self.signal_name = ''
        self._wake: Callable[[], None] | None = None
        self._on_request: list[Callable[[], None]] = []
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
        threading.Thread(target=self._wait, daemon=True, name='stop-signals').start()

    def attach(self, wake: Callable[[], None], on_request: Callable[[], None]) -> None:
        """``wake`` is called (from the signal thread) to wake the executor."""
        self._wake = wake
        self._on_request.append(on_request)
        if self.requested.is_set():
            wake()

    def _wait(self) -> None:
        sig = signal.sigwait(STOP_SIGNALS)
        self.signal_name = signal.Signals(sig).name
        self.requested.set()
        for cb in self._on_request:
            cb()
        if self._wake is not None:
            try:
                self._wake()
            except InvalidHandle:   # the node is already stopping (its guard condition
                pass                # destroyed): nothing is left to wake


def run_node(factory: Callable[[], Node]) -> int:
    """Create the node with ``factory``, spin it until SIGINT/SIGTERM, and end the process.
    (:func:`run_nodes` with one factory.)"""
    return run_nodes([factory])


def run_nodes(factories: Sequence[Callable[[], Node]]) -> int:
    """Create a node with each factory, spin them until SIGINT/SIGTERM, and end the process.

    Several factories compose their nodes in this one process (as a ROS 2 component container
    does): one executor waits on all their entities, each node keeps its name, parameters,
    topics, services and lifecycle (its own transitions, asked by the manager one by one);
    topics between them still go through the middleware. If one cannot be created, none runs.

    Spins the node with :class:`pam_pogo_common.executor.LeanExecutor` (subscriptions on a fast
    path); ``PAM_POGO_EXECUTOR=rclpy`` takes rclpy's SingleThreadedExecutor instead and
    ``events`` ``rclpy.experimental.EventsExecutor``, for
    measuring them side by side (measured here, rclpy 7.1.6, the events executor busy-spins at
    idle, 25-57 % of a core, does not fire timers and ignores SIGINT).
    Every node gets the ``realtime_priority`` parameter (:mod:`pam_pogo_common.realtime`).
    A node whose parameters cannot even be declared (a wrong type) exits with status 2; with
    ``autostart`` a failed configure does too (the reason printed). SIGINT and SIGTERM end the
    spin (:class:`_SignalStop`).

    The stop, in order: the executor lets go of the node's handles; ``destroy_node`` runs the
    node's own cleanup (the recorder closes its bag) and destroys its endpoints; rclpy is shut
    down and its context destroyed, which deletes the DDS participant (its shared-memory
    segments unlinked, its departure announced); then the process exits at once with
    ``os._exit``: nothing of ours is left to run, and the interpreter's finalization and the
    C++ libraries' static destructors (a fixed 100 ms sleep among them) would only add 150 ms
    to every node's stop. A teardown that hangs is ended by :class:`_ShutdownWatchdog` after
    ``SHUTDOWN_GRACE_S``, with the thread stacks logged. A node the project's launcher started
    stops when the launcher dies (:func:`_stop_with_launcher`). Never returns.
    """
    stop = _SignalStop()
    _stop_with_launcher()
    # SIGUSR1 prints every thread's stack (the launcher sends it to a node that has not
    # stopped on SIGINT before it escalates, so the log says where it was).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    rclpy.init(args=sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()
    watchdog = _ShutdownWatchdog()
    code = 0
    nodes: list[Node] = []
    executor = None
    try:
        code, executor = _spin(factories, nodes, stop, watchdog)
    except BaseException:  # noqa: BLE001 - a crash still gets the orderly teardown below
        traceback.print_exc()
        code = 1
    finally:
        watchdog.disarm('destroy_node')
        try:
            if executor is not None:
                executor.shutdown(timeout_sec=0.5)
        except BaseException:  # noqa: BLE001
            traceback.print_exc()
            code = code or 1
        for node in reversed(nodes):
            try:
                node.destroy_node()
            except BaseException:  # noqa: BLE001 - the others still get their cleanup
                traceback.print_exc()
                code = code or 1
        watchdog.arm('teardown')
        nodes.clear()
        node = executor = None
        gc.collect()                 # the last references to rcl handles, so that...
        rclpy.try_shutdown()
        context.destroy()            # ...this deletes the DDS participant now
        watchdog.disarm('done')
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


def _spin(factories: Sequence[Callable[[], Node]], nodes: list[Node], stop: _SignalStop,
          watchdog: _ShutdownWatchdog) -> tuple[int, object | None]:
    """Create the nodes (into ``nodes``, for the caller's teardown) and spin them until a stop;
    returns (exit code, executor)."""
    try:
        fifo = []
        for factory in factories:
            node = factory()
            nodes.append(node)
            if apply_realtime_priority(node):
                fifo.append(int(node.get_parameter(REALTIME_PARAM).value))
        if len(fifo) > 1:
            set_process_fifo(max(fifo))     # composed: the highest of its nodes' priorities
    except InvalidParameterValueException as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 2, None
    except InvalidParameterTypeException as exc:
        # A value of the wrong type (``-p activate_timeout_s:=30`` for a double): one line
        # naming it, as for a value out of range, not rclpy's traceback.
        text = str(exc.args[0])
        given = re.search(r"to '(-?\d+)' of type 'INTEGER', expecting type 'DOUBLE'", text)
        hint = (f' (a double is written with a decimal point: {given[1]}.0, not {given[1]})'
                if given else '')
        print(f'[FATAL] {text}{hint}', file=sys.stderr)
        return 2, None
    except (ValueError, KeyError) as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 2, None
    except Exception as exc:  # ConfigError and friends carry the reason
        if exc.__class__.__module__.startswith('pam_pogo_core'):
            print(f'[FATAL] {exc}', file=sys.stderr)
            return 2, None
        raise
    for node in nodes:
        if isinstance(node, ManagedNode) and node.autostart:
            if node.trigger('configure') != SUCCESS:
                return 2, None
    executor = None
    kind = os.environ.get(EXECUTOR_ENV, 'lean')
    if kind == 'events':
        try:
            from rclpy.experimental import EventsExecutor
            executor = EventsExecutor()
        except ImportError:
            executor = None
    if executor is None and kind == 'rclpy':
        executor = SingleThreadedExecutor()
    if executor is None:
        executor = LeanExecutor(*nodes)
    else:
        for node in nodes:
            executor.add_node(node)
    first = nodes[0]
    wake = first.create_guard_condition(lambda: None)
    stop.attach(wake.trigger, lambda: watchdog.arm('spin'))
    for node in nodes:
        if isinstance(node, ManagedNode) and node.autostart:
            executor.create_task(node.autostart_activate)
    try:
        while not stop.requested.is_set() and first.context.ok():
            executor.spin_once()
    except ExternalShutdownException:
        pass                    # the context was shut down by someone else
    return 0, executor
