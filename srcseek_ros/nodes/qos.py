"""The graph's QoS profiles, chosen per kind of traffic (documented in msg_docs/)."""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Streams we publish (odom, measurement, estimate, truth, switching points): reliable, so a
# recorder or estimator on this host loses nothing; a short queue bounds latency.
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

# Subscriptions to sensor streams that may come from a real driver (odom, measurement):
# best effort matches both reliable and best-effort publishers (SensorDataQoS drivers).
# Subscribed through ``_common.subscribe_sensor``: ROS 2's qos_overrides parameters may set
# reliability and depth (the simulated graph asks for reliable, depth 200).
SENSOR_IN = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)

# Guidance's estimate inputs (estimate, estimate/field, field_sd, velocity): reliable,
# depth 1 - guidance acts on the newest estimate at its next switching point, so when it
# falls behind, a backlog of older ones would only cost callbacks (four streams at the
# measurement rate: at 10x real time 400 a second) and delay the newest.
LATEST = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

# Velocity commands: reliable, depth 1 - only the newest command matters.
COMMAND = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)

# The guidance state: latched, and the last STATE_HISTORY transitions are kept, so a
# subscriber that matches late (discovery on a busy host takes a while) still receives the
# whole start-up sequence in order; a keep-last-1 reader of it sees just the current state.
STATE_HISTORY = 20
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=STATE_HISTORY,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Values that late joiners need (markers): latched.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

# /clock: as rclpy's TimeSource subscribes (best effort, depth 1); published reliable.
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                   reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE)

# graph/matched start-up readiness reports: latched, so the plant gets each node's latest
# report whenever it matches; a node re-reports only when its counts change.
MATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
