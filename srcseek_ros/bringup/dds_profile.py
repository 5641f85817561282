"""
The Fast DDS profile the simulated graph runs with: lost samples repaired in ms, not s.

Each node is a reliable reader of streams the plant paces at up to hundreds of messages
per wall second.  When a sample does not reach a reader the first time (measured: a
busy 2-core host, several samples in a row, e.g. a plant catching up), reliable delivery
holds every later sample of that writer back until the writer's next heartbeat has the
reader ask for it again: Fast DDS's default heartbeat period is 3 s, 30-60 s of
simulated time at 10-20x, long enough for the writer's keep-last history (``qos.STREAM``,
50 samples) to drop the sample for good and for the readers' queues to overflow.
Measured (``sim --params config/paper_stationary.yaml --rtf 10 --duration 60``, load
5-7 from other jobs): 245 of 600 measurements dropped with the defaults, none with a
20 ms heartbeat and immediate responses (Cyclone DDS's default heartbeat is 100 ms).

``sim`` writes the profile into its run directory and points Fast DDS at it through
``FASTRTPS_DEFAULT_PROFILES_FILE`` (and ``FASTDDS_DEFAULT_PROFILES_FILE``, its Fast DDS 3
name) for every node and its own participants - unless another RMW is chosen
(``RMW_IMPLEMENTATION``) or the user already gives a profile file, which then wins.  The
profile only sets the reliable protocol's timing; every QoS policy stays the node's.
"""

import os
from pathlib import Path
from typing import Dict, Mapping, MutableMapping, Optional

PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
FAST_DDS_RMWS = ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
FILE_NAME = 'fastdds_sim.xml'
HEARTBEAT_NS = 20_000_000

PROFILE = f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- Written by srcseek_ros sim (srcseek_ros/bringup/dds_profile.py): reliable repairs
     within {HEARTBEAT_NS // 1_000_000} ms instead of the 3 s default heartbeat period. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="srcseek_sim_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{HEARTBEAT_NS}</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>0</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="srcseek_sim_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay><sec>0</sec><nanosec>0</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
"""


def applies(env: Mapping[str, str]) -> bool:
    """Return whether ``env`` runs Fast DDS with no profile file of the user's."""
    return (env.get('RMW_IMPLEMENTATION', '').strip() in FAST_DDS_RMWS
            and not any(env.get(name, '').strip() for name in PROFILE_VARS))


def write(out_dir: Path) -> Path:
    """Write the profile into ``out_dir``; return its path."""
    path = Path(out_dir) / FILE_NAME
    path.write_text(PROFILE, encoding='utf-8')
    return path


def apply(env: MutableMapping[str, str], out_dir: Path) -> Optional[Path]:
    """Point ``env`` at a profile written into ``out_dir`` where it :func:`applies`."""
    if not applies(env):
        return None
    path = write(out_dir).resolve()
    for name in PROFILE_VARS:
        env[name] = str(path)
    return path


def apply_here(env: Dict[str, str]) -> None:
    """Give this process (its own participants, created after) ``env``'s profile setting."""
    for name in PROFILE_VARS:
        if name in env and not os.environ.get(name):
            os.environ[name] = env[name]
