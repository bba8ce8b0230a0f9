"""One writer per command stream, by graph introspection.

The DDS of these wheels has no security plugins, so SROS2 access control cannot keep a second
writer off ``/pam/valve_commands`` (a controller started twice, a stray ``ros2 topic pub``).
The plant and the safety node watch the writers of the command streams instead: arming is
refused, and an armed workcell vents, while a stream that must have one writer has more,
naming them. A writer is a publisher endpoint (its GID) in the graph; a killed process's
endpoints stay in the graph until its DDS lease expires (``config/fastdds.xml``).
"""
from __future__ import annotations

from typing import Any, Iterable


_UNKNOWN = '_NODE_NAME_UNKNOWN_'     # rmw's name for an endpoint whose node is not known yet


def _node_label(info: Any) -> str:
    if not info.node_name or info.node_name == _UNKNOWN:
        # The DDS endpoint is discovered a moment before the ROS discovery info that names
        # its node: the next look names it.
        return '(a writer not identified yet)'
    ns = info.node_namespace.rstrip('/')
    return f'{ns}/{info.node_name}'


class SingleWriterWatch:
    """Checks that each of ``topics`` has at most one publisher in ``node``'s graph view."""

    def __init__(self, node: Any, topics: Iterable[str]) -> None:
        self.node = node
        self.topics = tuple(topics)

    def writers(self, topic: str) -> list[str]:
        """The nodes publishing ``topic`` (one entry per publisher endpoint)."""
        return sorted(_node_label(i) for i in self.node.get_publishers_info_by_topic(topic))

    def problems(self) -> list[str]:
        """One phrase per stream with more than one writer ([] when every stream has at most
        one)."""
        out = []
        for topic in self.topics:
            names = self.writers(topic)
            if len(names) > 1:
                out.append(f'{topic} has {len(names)} writers ({", ".join(names)}); it must '
                           'have one')
        return out
