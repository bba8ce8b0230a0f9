"""Real-time scheduling of a node process (``realtime_priority`` parameter of every node).

In realtime mode the 500 Hz loop crosses three processes per sample; under the default
time-sharing scheduler any of them can wait a full time slice behind another runnable thread,
and the loop then queues samples behind it. ``SCHED_FIFO`` lets a woken loop thread preempt
everything that is not real-time, as ros2_control's controller manager does for its update
thread. Applied to every thread of the process (the executor and the DDS threads that hand it
the samples), after the node is created.

Refused, with the reason logged, never fatal:

* in lockstep (``use_sim_time`` or the plant's ``lockstep`` true): the lockstep loop runs as fast
  as the graph goes, and at a real-time priority it would starve every other process (recorder,
  clients) down to the kernel's real-time throttling share;
* without the permission (root, ``CAP_SYS_NICE`` or an ``rtprio`` limit, e.g. ``ulimit -r``).
"""
from __future__ import annotations

import os
from pathlib import Path

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.node import Node

PARAM = 'realtime_priority'
MAX_PRIORITY = 98   # 99 is the kernel's own (watchdog, migration threads)


def set_process_fifo(priority: int) -> int:
    """Put every thread of this process under SCHED_FIFO at ``priority`` (0: SCHED_OTHER).

    Threads created later inherit the policy of their creator. Returns the number of threads
    changed. Raises PermissionError without the right to, ValueError for a bad priority.
    """
    priority = int(priority)
    if not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f'{PARAM} must be in 0..{MAX_PRIORITY}, got {priority}')
    policy = os.SCHED_FIFO if priority > 0 else os.SCHED_OTHER
    changed = 0
    for tid in Path('/proc/self/task').iterdir():
        try:
            os.sched_setscheduler(int(tid.name), policy, os.sched_param(priority))
        except ProcessLookupError:
            continue        # the thread ended meanwhile
        changed += 1
    return changed


def apply_realtime_priority(node: Node) -> bool:
    """Declare ``realtime_priority`` on ``node`` (read-only; 0 = normal scheduling, the default)
    and apply it. Returns whether the process now runs under SCHED_FIFO."""
    desc = ParameterDescriptor(
        description='SCHED_FIFO priority of this process in realtime mode (1-98; 0: the normal '
                    'scheduler); refused in lockstep and without the permission',
        read_only=True, integer_range=[IntegerRange(from_value=0, to_value=MAX_PRIORITY,
                                                    step=1)])
    priority = int(node.declare_parameter(PARAM, 0, desc).value)
    if priority <= 0:
        return False
    lockstep = (bool(node.get_parameter('use_sim_time').value)
                or (node.has_parameter('lockstep') and bool(node.get_parameter('lockstep').value)))
    log = node.get_logger()
    if lockstep:
        log.warn(f'{PARAM} {priority} ignored: lockstep runs the loop as fast as it goes, and at '
                 'a real-time priority it would starve every other process')
        return False
    try:
        n = set_process_fifo(priority)
    except PermissionError:
        log.warn(f'{PARAM} {priority} not applied: no permission for SCHED_FIFO (needs root, '
                 'CAP_SYS_NICE or an rtprio limit, e.g. "ulimit -r 99" / limits.conf); running '
                 'under the normal scheduler')
        return False
    log.info(f'SCHED_FIFO priority {priority} on {n} threads')
    return True
