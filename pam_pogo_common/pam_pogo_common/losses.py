"""Counting the samples a reader never processed, from the numbers of those it did.

A reader of a 500 Hz stream loses samples in two ways, both silent in DDS: its keep-last
history replaces the oldest when it falls behind (the loop's readers keep only the newest on
purpose, ``qos.LOOP_LATEST``; the recorder's 2000-deep queue overflows if it is starved for
4 s), or the transport never delivers one. Either way the numbers of the samples it does get
jump: the plant's step for the loop's readers, the writer's publication sequence number for
the recorder. :class:`GapCounter` sums the jumps; the nodes report them on ``/diagnostics``
(:func:`loss_status`) and in their stop line.
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks

from pam_pogo_common import qos
from pam_pogo_core import topics


class GapCounter:
    """The numbers a reader skipped, from those it got in order (one writer, numbers rising
    by one per sample). A number again (a re-published sample) counts nothing; a smaller one
    is a new writer (a restarted node: sequences start again) and restarts the count there."""

    __slots__ = ('last', 'samples', 'skipped', 'longest', 'restarts')

    def __init__(self) -> None:
        self.last: int | None = None
        self.samples = 0      # numbers seen
        self.skipped = 0      # numbers between two seen ones that were never seen
        self.longest = 0      # the longest run of those
        self.restarts = 0     # times the numbers went back (a new writer)

    def add(self, number: int) -> int:
        """Count ``number``; returns how many were skipped just before it."""
        last = self.last
        self.samples += 1
        self.last = number
        if last is None or number == last + 1:
            return 0
        if number <= last:
            if number < last:
                self.restarts += 1
            else:
                self.last = last
            return 0
        gap = number - last - 1
        self.skipped += gap
        if gap > self.longest:
            self.longest = gap
        return gap

    def summary(self) -> str:
        return f'{self.samples} samples, {self.skipped} skipped (longest run {self.longest})'


def loss_status(name: str, hardware_id: str, counters: dict[str, GapCounter],
                what: str) -> DiagnosticStatus:
    """A /diagnostics status of ``counters`` (topic -> counter): WARN once any skipped.
    ``what`` says what a skipped number is (e.g. 'steps superseded or lost')."""
    skipped = sum(c.skipped for c in counters.values())
    status = DiagnosticStatus(name=name, hardware_id=hardware_id)
    status.level = DiagnosticStatus.WARN if skipped else DiagnosticStatus.OK
    status.message = f'{skipped} {what}' if skipped else 'no sample skipped'
    for topic, c in counters.items():
        status.values += [KeyValue(key=f'{topic} samples', value=str(c.samples)),
                          KeyValue(key=f'{topic} skipped', value=str(c.skipped)),
                          KeyValue(key=f'{topic} longest_skip', value=str(c.longest))]
    return status


def report_losses(node, name: str, counters: dict[str, GapCounter], what: str,
                  period_s: float = 1.0) -> None:
    """Publish ``counters`` on ``/diagnostics`` every ``period_s`` of wall time (steady clock:
    in lockstep sim time stands still while the loop waits). Call in ``configure_node``: the
    publisher and timer go with the node's configuration."""
    pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.EVENTS,
                                event_callbacks=PublisherEventCallbacks(
                                    use_default_callbacks=False))
    hardware_id = node.get_fully_qualified_name()

    def publish() -> None:
        msg = DiagnosticArray(status=[loss_status(name, hardware_id, counters, what)])
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
    node.create_timer(period_s, publish, clock=Clock(clock_type=ClockType.STEADY_TIME))
