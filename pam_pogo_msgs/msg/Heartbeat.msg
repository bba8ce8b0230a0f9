# Liveness of a node, used by the safety watchdog and by the plant's dead-man check.
std_msgs/Header header        # stamp: time of the newest sample the sender has processed
string node                   # sender's fully qualified node name
uint64 step                   # newest plant step the sender has processed
uint32 vents                  # safety node: vent commands it has sent so far; a heartbeat with a count the plant has
                              # not seen yet vents it at once, whichever of /pam/vent and this arrives first
