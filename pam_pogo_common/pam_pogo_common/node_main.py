"""The Jazzy ``main()`` shared by every node executable."""
from __future__ import annotations

import ctypes
import faulthandler
import os
import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node

from pam_pogo_common.launcher import LAUNCHER_PID_ENV
from pam_pogo_common.lifecycle import SUCCESS, ManagedNode
from pam_pogo_common.realtime import apply_realtime_priority

SHUTDOWN_GRACE_S = 5.0


class _ShutdownWatchdog:
    """Ends a process whose shutdown is stuck, after printing every thread's stack.

    Armed when the shutdown is requested (SIGINT/SIGTERM, through the context's on-shutdown
    hook) and again for the middleware teardown after the node is destroyed. The node's own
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
        """Start the clock for ``stage``; ``'spin'`` only while spinning, and only once (the
        on-shutdown hook also runs when the teardown shuts the context down)."""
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


_PR_SET_PDEATHSIG = 1


def _stop_with_launcher() -> None:
    """Ask the kernel for a SIGINT when the launcher that started this node dies.

    The launcher (:mod:`pam_pogo_common.launcher`) starts each node in its own session, so a
    terminal's Ctrl-C reaches only the launcher, which stops the graph. If the launcher dies
    without doing so (SIGKILL, or SIGTERM to a script that does not catch it) the nodes would
    run on, spinning: with ``PR_SET_PDEATHSIG`` they get the SIGINT of a normal stop instead
    (the recorder still closes its bag). Only when the launcher named in the environment is
    this process's parent: a node started by ``ros2 run`` or ``ros2 launch`` is left alone.
    """
    launcher = os.environ.get(LAUNCHER_PID_ENV, '')
    if not launcher.isdigit() or not sys.platform.startswith('linux'):
        return
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return
    prctl(_PR_SET_PDEATHSIG, int(signal.SIGINT), 0, 0, 0)
    if os.getppid() == int(launcher):
        return
    prctl(_PR_SET_PDEATHSIG, 0, 0, 0, 0)   # started by something else in between
    try:
        os.kill(int(launcher), 0)
    except ProcessLookupError:             # the launcher died before the link was made
        print('[FATAL] the launcher that started this node is gone', file=sys.stderr)
        raise SystemExit(1) from None
    except PermissionError:
        pass


def run_node(factory: Callable[[], Node], *, events_executor: bool = False) -> int:
    """Create the node with ``factory`` and spin it until shutdown.

    Spins a SingleThreadedExecutor. ``events_executor=True`` tries
    ``rclpy.experimental.EventsExecutor`` instead; measured here (rclpy 7.1.6) it busy-spins at
    idle (25-57 % of a core), does not fire timers and ignores SIGINT, so no node uses it.
    Every node gets the ``realtime_priority`` parameter (:mod:`pam_pogo_common.realtime`). A
    node whose start-up
    validation fails raises ValueError/ConfigError in the factory: the reason is printed and the
    process exits with status 2 (nothing is half-started). A shutdown that hangs is ended by
    :class:`_ShutdownWatchdog` after ``SHUTDOWN_GRACE_S``, with the thread stacks logged. A node
    the project's launcher started stops (SIGINT) when the launcher dies
    (:func:`_stop_with_launcher`).
    """
    _stop_with_launcher()
    rclpy.init(args=sys.argv)
    node = None
    watchdog = _ShutdownWatchdog()
    stopping = threading.Event()

    def on_shutdown() -> None:
        stopping.set()
        watchdog.arm('spin')
    try:
        try:
            node = factory()
            node.context.on_shutdown(on_shutdown)
            apply_realtime_priority(node)
        except InvalidParameterValueException as exc:
            print(f'[FATAL] {exc}', file=sys.stderr)
            return 2
        except (ValueError, KeyError) as exc:
            print(f'[FATAL] {exc}', file=sys.stderr)
            return 2
        except Exception as exc:  # ConfigError and friends carry the reason
            if exc.__class__.__module__.startswith('pam_pogo_core'):
                print(f'[FATAL] {exc}', file=sys.stderr)
                return 2
            raise
        if isinstance(node, ManagedNode) and node.autostart:
            if node.trigger('configure') != SUCCESS:
                return 2
        executor = None
        if events_executor:
            try:
                from rclpy.experimental import EventsExecutor
                executor = EventsExecutor()
            except ImportError:
                executor = None
        if executor is None:
            executor = SingleThreadedExecutor()
        executor.add_node(node)
        if isinstance(node, ManagedNode) and node.autostart:
            executor.create_task(node.autostart_activate)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001
        # A take or wait-set build racing the SIGINT shutdown raises RCLError/RuntimeError
        # ("Unable to convert call argument") once the context is going: that is a clean stop,
        # not a crash. Anything else is re-raised.
        if rclpy.ok() and not stopping.is_set():
            raise
    finally:
        watchdog.disarm('destroy_node')
        if node is not None:
            node.destroy_node()
        watchdog.arm('teardown')
        rclpy.try_shutdown()
        watchdog.disarm('done')
    return 0
