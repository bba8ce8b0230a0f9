# Event in a session (condition start/end, mode change, operator note), recorded in the bag.
std_msgs/Header header        # stamp: time of the event
string kind                   # "condition_start", "condition_end", "mode", "note", ...
string label                  # e.g. condition "C"
string detail                 # free text or JSON
