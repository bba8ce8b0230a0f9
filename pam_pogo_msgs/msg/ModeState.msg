# Current operating mode of the workcell, latched (transient-local) by the replay/mode manager.
std_msgs/Header header        # stamp: time of the last mode change
string mode                   # "vented", "backdrive", "teach" or "replay"
bool sync                     # replay timing adjusted by the phase estimate
string estimator              # "state" or "footswitch"
bool pogo                     # POGO replayed (or taught) together with PAM
float64[9] amplitude_scale    # per-axis scale of the reference about its midrange [1]
float64[9] offset             # per-axis offset added to the reference [m or rad]
bool reference_available      # a mean trajectory is loaded
bool reference_has_pogo       # the loaded mean trajectory includes taught POGO axes
float64 reference_period_s    # T0 of the loaded mean trajectory [s]
string assist                 # "fixed" or "adaptive" (requested; in force from the next replay cycle)
string gain_schedule          # the gain schedule requested ("constant": none); the one in force is /pam/assist's
string message                # reason of the last change
