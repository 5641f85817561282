"""Topic names of the graph (all relative, so a namespace per robot works; see msg_docs/)."""

CMD_VEL = 'cmd_vel'
ODOM = 'odom'
MEASUREMENT = 'measurement'
TRUTH = 'source/truth'
ESTIMATE = 'estimate'
ESTIMATE_MARKERS = 'estimate/markers'
SWITCH_POINT = 'guidance/switch_point'
DIRECTION = 'guidance/direction'
LAMBDA = 'guidance/lambda'
STATE = 'guidance/state'
CONVERGED = 'guidance/converged'
GUIDANCE_MARKERS = 'guidance/markers'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'

ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
