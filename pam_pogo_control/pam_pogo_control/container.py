"""A process holding several of the workcell's nodes (composition, as a ROS 2 component
container does): ``ros2 run pam_pogo_control container kinematics controller --ros-args ...``.

Each node named on the command line is created as its own executable would create it (same
class, same default name, same parameters and lifecycle) and all of them are spun by one
executor (:func:`pam_pogo_common.node_main.run_nodes`). What it saves is the process between
them: one wake-up of one process per message instead of a wake-up of each, on a machine where
the loop's three Python processes share two cores (docs/ARCHITECTURE.md, "Composition").
Parameter files keyed by node name apply to their node only; a node-targeted remap
(``-r kinematics:__node:=other``) renames one node. The graph file's ``process:`` key puts
nodes into one container (:mod:`pam_pogo_common.launcher`).
"""
from __future__ import annotations

import importlib
import sys
from typing import Callable

from rclpy.utilities import remove_ros_args

from pam_pogo_common.launcher import COMPONENTS
from pam_pogo_common.node_main import run_nodes

USAGE = ('usage: container NODE [NODE ...] [--ros-args ...]\n'
         f'  NODE: one of {", ".join(COMPONENTS)} (each at most once)')


def component(name: str) -> Callable:
    """The node class of executable ``name``; ValueError for an unknown name."""
    target = COMPONENTS.get(name)
    if target is None:
        raise ValueError(f'container: unknown node {name!r}; one of {", ".join(COMPONENTS)}')
    module, attr = target.split(':')
    return getattr(importlib.import_module(module), attr)


def parse(argv: list[str]) -> list[str]:
    """The node names of a command line (ROS arguments removed); ValueError if it has none,
    an unknown one or one twice."""
    names = remove_ros_args(argv)[1:]
    if not names or any(n.startswith('-') for n in names):
        raise ValueError(USAGE)
    if len(set(names)) != len(names):
        raise ValueError(f'container: a node named twice in {names}')
    for n in names:
        component(n)
    return names


def main() -> int:
    try:
        names = parse(sys.argv)
    except ValueError as exc:
        print(f'[FATAL] {exc}', file=sys.stderr)
        return 2
    return run_nodes([component(n) for n in names])


if __name__ == '__main__':
    sys.exit(main())
