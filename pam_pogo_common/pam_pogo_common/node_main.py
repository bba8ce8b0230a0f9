"""The Jazzy ``main()`` shared by every node executable."""
from __future__ import annotations

import sys
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node

from pam_pogo_common.realtime import apply_realtime_priority


def run_node(factory: Callable[[], Node], *, events_executor: bool = False) -> int:
    """Create the node with ``factory`` and spin it until shutdown.

    Spins a SingleThreadedExecutor. ``events_executor=True`` tries
    ``rclpy.experimental.EventsExecutor`` instead; measured here (rclpy 7.1.6) it busy-spins at
    idle (25-57 % of a core), does not fire timers and ignores SIGINT, so no node uses it.
    Every node gets the ``realtime_priority`` parameter (:mod:`pam_pogo_common.realtime`). A
    node whose start-up
    validation fails raises ValueError/ConfigError in the factory: the reason is printed and the
    process exits with status 2 (nothing is half-started).
    """
    rclpy.init(args=sys.argv)
    node = None
    try:
        try:
            node = factory()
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
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001
        # A take or wait-set build racing the SIGINT shutdown raises RCLError/RuntimeError once
        # the context is gone: that is a clean stop, not a crash. Anything else is re-raised.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
