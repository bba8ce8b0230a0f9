# Safety state, latched (transient-local). The graph starts VENTED.
uint8 STATE_VENTED=0
uint8 STATE_ARMED=1
std_msgs/Header header        # stamp: time of this status
uint8 state                   # STATE_VENTED or STATE_ARMED
bool fault_active             # some fault condition holds right now (a reset would be refused)
string fault_name             # monitor that tripped (latched), "" when none since the last reset
float64 fault_value           # value that tripped it [unit of the monitor]
float64 fault_threshold       # its configured threshold [unit of the monitor]
builtin_interfaces/Time fault_stamp  # time of fault onset
string message                # human-readable explanation
