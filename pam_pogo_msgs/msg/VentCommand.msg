# Relief-valve command from the safety node straight to the plant (never through the controller).
std_msgs/Header header        # stamp: time the fault was detected
bool vent                     # true: open every relief valve now; the plant latches it until reset
string reason                 # name of the fault or switch that caused the vent
