"""QoS profiles chosen per stream kind (docs/ARCHITECTURE.md, "Streams a late joiner must not
miss", says why each).

* ``LOOP``: the readers of the 500 Hz control-loop streams. Reliable (a lost sample would stall
  lockstep), keep-last 10 so a slow reader sees fresh data, volatile.
* ``LOOP_LATEST``: the loop's own readers of the sample each cycle answers (the kinematics
  node's cylinder states, the controller's kinematic state): the same with keep-last 1, so
  a reader that fell behind in realtime answers the newest sample, not a backlog of stale
  ones each a cycle later. In lockstep nothing is lost: sample k + 1 is not published before
  k is answered. The samples superseded are counted from the step numbers
  (:mod:`pam_pogo_common.losses`).
* ``LOOP_WRITER``: the writers of those streams: the same with keep-last 2000 (4 s at 500 Hz),
  so a reliable reader that lost samples (the recorder, which asks for 2000, starved of CPU
  on a loaded machine) is repaired from the writer's history. The repair waits for the
  writer's next heartbeat, every 3 s by Fast DDS's default: with the 100 samples kept before
  (0.2 s, 0.4 s at lockstep speed) a recorder starved for a moment lost ~40 consecutive steps
  of every stream in one fresh-clone suite out of five. The loop's own readers keep their 10.
* ``LATCHED``: state a late joiner must see (mode, safety status, vent, mean trajectory):
  reliable, transient-local, depth 1.
* ``SESSION_EVENTS``: the session's events (condition start/end): reliable, transient-local,
  keep-last 100, so a recorder that subscribes late still gets the session's first events.
* ``EVENTS``: periodic reports (diagnostics, the replay's per-cycle assistance /pam/assist),
  reliable, keep a longer history, volatile: a session records those made during it.
"""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

LOOP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                  reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LOOP_LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
LOOP_WRITER = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
SESSION_EVENTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                            reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)
