"""
Pairing measurements with odometry: the estimator's policy, shared with offline tools.

A measurement carries the stamp of the instant it was sampled; the estimator needs the
agent pose at that stamp.  Odometry arrives on its own stream, usually a little later
than the measurement taken at the same instant, so a measurement newer than the newest
odometry waits in a FIFO until odometry passes its stamp (then the pose is interpolated
between the neighbouring samples).  It stops waiting when a message ``pair_timeout``
newer (in stamp time, measurement or odometry) has arrived, or when more than
``pending_depth`` measurements wait; it is then paired by extrapolating the last
odometry motion at most ``max_extrapolation`` seconds, or dropped as unpaired.  A
measurement older than the whole pose buffer is dropped too.  Measurements come out in
the order they went in, so the filter always runs forward in time.

No rclpy here: the ``estimator`` node and ``reestimate`` (offline, on a bag) use the same
:class:`Pairing`, so a bag is re-estimated exactly as the node paired it live.
"""

from collections import deque
from dataclasses import dataclass
from typing import Any, Deque, List, Optional, Tuple

from srcseek_ros.core import pose_buffer as pb
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import FieldEstimate, measurement_range
from srcseek_ros.core.params import ParamSpec
from srcseek_ros.core.unicycle import Pose2D

NS_PER_S = 1_000_000_000

# The pairing parameters, as the estimator node declares them (and reestimate reads them).
PARAMS: Tuple[ParamSpec, ...] = (
    ParamSpec('estimator.pose_buffer_length', 400,
              'Odometry samples kept for pairing (at 20 Hz, 400 = 20 s).',
              minimum=2, maximum=1000000),
    ParamSpec('estimator.pair_timeout', 0.25,
              'How long (s, stamp time) a measurement newer than the newest odometry waits '
              'for odometry to pass its stamp.', minimum=0.0, maximum=60.0),
    ParamSpec('estimator.max_extrapolation', 0.1,
              'After the wait, largest extrapolation (s) of the last odometry motion to '
              'pair a measurement; beyond it the measurement is dropped.',
              minimum=0.0, maximum=10.0),
    ParamSpec('estimator.pending_depth', 20,
              'Most measurements waiting for odometry; the oldest is resolved when full.',
              minimum=1, maximum=100000),
)
PARAM_NAMES = tuple(s.name for s in PARAMS)


@dataclass(frozen=True)
class Outcome:
    """What became of one measurement: paired (``pose`` set) or dropped (``detail``)."""

    item: Any
    ns: int
    pose: Optional[Pose2D]
    status: str          # pose_buffer EXACT / INTERPOLATED / EXTRAPOLATED, or 'unpaired'
    detail: str = ''

    @property
    def paired(self) -> bool:
        """Whether a pose was found."""
        return self.pose is not None


UNPAIRED = 'unpaired'


class Pairing:
    """The waiting queue and pose buffer; feed odometry and measurements, drain outcomes."""

    def __init__(self, buffer_length: int = 400, pair_timeout: float = 0.25,
                 max_extrapolation: float = 0.1, pending_depth: int = 20):
        """Keep ``buffer_length`` odometry samples; the other settings as in the module."""
        self.poses = pb.PoseBuffer(buffer_length)
        self._pending: Deque[Tuple[int, Any]] = deque()
        self.pair_timeout = pair_timeout
        self.max_extrapolation = max_extrapolation
        self.pending_depth = pending_depth
        self.newest_ns = -1

    @classmethod
    def from_params(cls, p) -> 'Pairing':
        """Build from a mapping holding the :data:`PARAMS` names."""
        return cls(p['estimator.pose_buffer_length'], p['estimator.pair_timeout'],
                   p['estimator.max_extrapolation'], p['estimator.pending_depth'])

    def configure(self, pair_timeout: Optional[float] = None,
                  max_extrapolation: Optional[float] = None,
                  pending_depth: Optional[int] = None) -> None:
        """Change the waiting settings (the pose buffer keeps its length)."""
        if pair_timeout is not None:
            self.pair_timeout = pair_timeout
        if max_extrapolation is not None:
            self.max_extrapolation = max_extrapolation
        if pending_depth is not None:
            self.pending_depth = pending_depth

    def __len__(self) -> int:
        """Return the number of measurements waiting."""
        return len(self._pending)

    def clear(self) -> None:
        """Forget odometry, waiting measurements and the newest stamp."""
        self.poses.clear()
        self._pending.clear()
        self.newest_ns = -1

    def add_odometry(self, ns: int, pose: Pose2D) -> str:
        """Add an odometry pose (pose_buffer ADDED / REPLACED / OUT_OF_ORDER / NON_FINITE)."""
        result = self.poses.add(ns / NS_PER_S, pose)
        if result in (pb.ADDED, pb.REPLACED):
            self.newest_ns = max(self.newest_ns, ns)
        return result

    def add_measurement(self, ns: int, item: Any) -> None:
        """Queue a measurement stamped ``ns`` (the caller checked it is newer than the last)."""
        self.newest_ns = max(self.newest_ns, ns)
        self._pending.append((ns, item))

    def drain(self, flush: bool = False) -> List[Outcome]:
        """
        Resolve waiting measurements, oldest first, as far as odometry allows.

        ``flush`` resolves every waiting measurement now (extrapolating or dropping), as at
        the end of a recording.
        """
        out: List[Outcome] = []
        wait_ns = int(round(self.pair_timeout * NS_PER_S))
        while self._pending:
            ns, item = self._pending[0]
            t = ns / NS_PER_S
            found = self.poses.lookup(t)
            if found.ok:
                self._pending.popleft()
                out.append(Outcome(item, ns, found.pose, found.status))
                continue
            if found.status == pb.TOO_OLD:
                self._pending.popleft()
                out.append(Outcome(item, ns, None, UNPAIRED,
                                   f'older than the oldest odometry '
                                   f'({self.poses.oldest_time:.3f} s)'))
                continue
            full = len(self._pending) > self.pending_depth
            if not (flush or full) and self.newest_ns - ns < wait_ns:
                break  # wait for odometry to pass its stamp
            self._pending.popleft()
            found = self.poses.lookup(t, self.max_extrapolation)
            if found.ok:
                out.append(Outcome(item, ns, found.pose, found.status))
            else:
                newest = self.poses.newest_time
                out.append(Outcome(item, ns, None, UNPAIRED, 'no odometry ' + (
                    'yet' if newest is None else
                    f'within {self.max_extrapolation} s (newest {newest:.3f} s)')))
        return out


def plausible_range(field: GaussianField, n_sigma: float,
                    estimate: Optional[FieldEstimate] = None) -> Tuple[float, float]:
    """
    Measurement values the field model can produce, widened by ``n_sigma`` noise std.

    ``z = b + h + mu_v + v`` with ``0 <= h <= A``: a value outside
    ``[mu_v + b - n sd, A + b + mu_v + n sd]`` is a sensor fault, not a reading.  With a
    field ``estimate`` (an estimator's ``field_estimate()``) the band follows it, and
    while the amplitude is estimated there is no upper bound
    (:func:`srcseek_ros.core.field_model.measurement_range`).  ``n_sigma`` 0 means no bound.
    """
    return measurement_range(field, n_sigma, estimate)
