"""Topic and service names of the workcell graph (absolute, so remapping stays explicit).

Plain strings, so they live in the ROS-free core: the nodes publish on these constants, and
analysis, the in-process runner and the bag tools name the topics they read with the same ones.
"""

# Hardware contract (plant or hardware driver)
CYLINDER_STATES = '/pam/cylinder_states'    # pam_pogo_msgs/CylinderStates, 500 Hz
FOOTSWITCHES = '/pam/footswitches'          # pam_pogo_msgs/Footswitches, 500 Hz
EMG = '/pam/emg'                            # pam_pogo_msgs/EmgBlock, 1 kHz in 2-sample blocks
VALVE_COMMANDS = '/pam/valve_commands'      # pam_pogo_msgs/ValveCommands, 500 Hz
VENT = '/pam/vent'                          # pam_pogo_msgs/VentCommand, latched
PLANT_RESET_VENT = '/plant/reset_vent'      # std_srvs/Trigger (honoured only with safety alive)
CLOCK = '/clock'                            # rosgraph_msgs/Clock (lockstep)
GROUND_TRUTH = '/sim/ground_truth'          # pam_pogo_msgs/GroundTruth, evaluation only

# Kinematics / control / replay
KINEMATIC_STATE = '/pam/kinematic_state'    # pam_pogo_msgs/KinematicState, 500 Hz
REFERENCE = '/pam/reference'                # pam_pogo_msgs/ReferenceState, 500 Hz
CONTROLLER_STATUS = '/pam/controller_status'  # pam_pogo_msgs/ControllerStatus, 500 Hz
GAIT_PHASE = '/pam/gait_phase'              # pam_pogo_msgs/GaitPhase, 500 Hz
ASSIST = '/pam/assist'                      # pam_pogo_msgs/AssistState, per replay cycle
MODE = '/pam/mode'                          # pam_pogo_msgs/ModeState, latched
MEAN_TRAJECTORY = '/pam/mean_trajectory'    # pam_pogo_msgs/MeanTrajectory, latched
SET_MODE = '/replay/set_mode'               # pam_pogo_msgs/SetMode
SAVE_REFERENCE = '/replay/save_reference'   # pam_pogo_msgs/FilePath
LOAD_REFERENCE = '/replay/load_reference'   # pam_pogo_msgs/FilePath

# Safety
SAFETY_STATUS = '/safety/status'            # pam_pogo_msgs/SafetyStatus, latched
SAFETY_HEARTBEAT = '/safety/heartbeat'      # pam_pogo_msgs/Heartbeat, every processed sample
SAFETY_RESET = '/safety/reset'              # std_srvs/Trigger: arm / reset (refused while a fault holds)
OPERATOR_VENT = '/safety/operator_vent'     # std_srvs/Trigger: operator's manual vent switch
PATIENT_VENT = '/safety/patient_vent'       # std_srvs/Trigger: patient's manual vent switch
DIAGNOSTICS = '/diagnostics'                # diagnostic_msgs/DiagnosticArray

# Sessions
SESSION_EVENTS = '/session/events'          # pam_pogo_msgs/SessionEvent
RECORDER_START = '/recorder/start'          # pam_pogo_msgs/StartSession
RECORDER_STOP = '/recorder/stop'            # std_srvs/Trigger

# The 500 Hz streams (and /clock), one writer each (docs/ARCHITECTURE.md, "One writer per
# command stream"): their publication sequence numbers number the samples.
STREAMS = (CYLINDER_STATES, FOOTSWITCHES, GROUND_TRUTH, CLOCK, KINEMATIC_STATE, REFERENCE,
           GAIT_PHASE, VALVE_COMMANDS, CONTROLLER_STATUS, SAFETY_HEARTBEAT)

# The topic links between the nodes of the full graph (node names as in config/graph.yaml):
# (topic, publishing node, subscribing node). The launcher's ready barrier waits for every link
# whose two nodes are in the graph it brought up.
LINKS = (
    (CYLINDER_STATES, 'plant', 'kinematics'),
    (CYLINDER_STATES, 'plant', 'safety'),
    (FOOTSWITCHES, 'plant', 'replay'),
    (KINEMATIC_STATE, 'kinematics', 'controller'),
    (KINEMATIC_STATE, 'kinematics', 'replay'),
    (KINEMATIC_STATE, 'kinematics', 'safety'),
    (REFERENCE, 'replay', 'controller'),
    (GAIT_PHASE, 'replay', 'safety'),
    (MODE, 'replay', 'controller'),
    (VALVE_COMMANDS, 'controller', 'plant'),
    (CONTROLLER_STATUS, 'controller', 'safety'),
    (SAFETY_STATUS, 'safety', 'controller'),
    (SAFETY_STATUS, 'safety', 'replay'),
    (SAFETY_HEARTBEAT, 'safety', 'plant'),
    (VENT, 'safety', 'plant'),
)

__all__ = (
    'CYLINDER_STATES', 'FOOTSWITCHES', 'EMG', 'VALVE_COMMANDS', 'VENT', 'PLANT_RESET_VENT', 'CLOCK',
    'GROUND_TRUTH', 'KINEMATIC_STATE', 'REFERENCE', 'CONTROLLER_STATUS', 'GAIT_PHASE', 'ASSIST', 'MODE',
    'MEAN_TRAJECTORY', 'SET_MODE', 'SAVE_REFERENCE', 'LOAD_REFERENCE', 'SAFETY_STATUS',
    'SAFETY_HEARTBEAT', 'SAFETY_RESET', 'OPERATOR_VENT', 'PATIENT_VENT', 'DIAGNOSTICS',
    'SESSION_EVENTS', 'RECORDER_START', 'RECORDER_STOP', 'STREAMS', 'LINKS',
)
