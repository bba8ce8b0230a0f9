"""QoS profiles chosen per stream kind.

* ``LOOP``: the 500 Hz control-loop streams. Reliable (a lost sample would stall lockstep),
  keep-last with a small depth so a slow reader sees fresh data, volatile.
* ``LATCHED``: state a late joiner must see (mode, safety status, vent, mean trajectory):
  reliable, transient-local, depth 1.
* ``EVENTS``: commands and events, reliable, keep a longer history.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                  reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
