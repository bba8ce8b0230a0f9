"""The string values of the messages' mode and reason fields, defined once for writer and reader.

``pam_pogo_msgs/ControllerStatus.mode`` is written by :class:`pam_pogo_core.control.Controller`
and read by the safety node (a controller not ``safe`` while armed is watched for force errors)
and by the in-process runner; a module of its own so that a reader need not import the
controller.
"""

#: ControllerStatus.mode: valves closed / zero net force plus weight compensation / PD tracking.
MODE_SAFE = 'safe'
MODE_BACKDRIVE = 'backdrive'
MODE_POSITION = 'position'
CONTROLLER_MODES = (MODE_SAFE, MODE_BACKDRIVE, MODE_POSITION)
#: ControllerStatus.reason of a step whose reference had non-finite values (backdrive).
REASON_REFERENCE_NOT_FINITE = 'backdrive: reference not finite'
