# Relief-valve command from the safety node straight to the plant (never through the controller).
std_msgs/Header header        # stamp: time the fault was detected
bool vent                     # true: open every relief valve now; the plant latches it until reset
string reason                 # name of the fault or switch that caused the vent
uint32 number                 # the safety node's count of vent commands (Heartbeat.vents) once this one is sent;
                              # 0: unnumbered (another sender). A plant that applied it takes the count as seen,
                              # so a heartbeat bringing the same count after a reset does not vent again
