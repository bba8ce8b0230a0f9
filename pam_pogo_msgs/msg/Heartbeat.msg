# Liveness of a node, used by the safety watchdog and by the plant's dead-man check.
std_msgs/Header header        # stamp: time of the newest sample the sender has processed
string node                   # sender's fully qualified node name
uint64 step                   # newest plant step the sender has processed
