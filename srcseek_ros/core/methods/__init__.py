"""
Guidance methods: the paper's switched-turn strategy and the peers it argues against.

Every method drives the same unicycle within the same bounds (``agent.speed``,
``agent.turn_rate``), is fed the same readings (and, if it uses one, the same estimate)
and answers the same calls, :class:`GuidanceMethod`, so the batch simulator
(``core/closed_loop.py``) and the guidance node run any of them through
:func:`make_method`:

- ``switched_turn``: the paper's loops (:class:`~srcseek_ros.core.guidance.LoopSwitchingGuidance`,
  ``guidance.strategy`` est / info / joint);
- ``mts``: Maxima Turn Switching (:mod:`.mts`);
- ``gdts``: Gradient Direction Turn Switching (:mod:`.gdts`);
- ``esc``: extremum seeking for a unicycle (:mod:`.esc`);
- ``fim_gradient``: EKF estimate and Fisher-information gradient (:mod:`.fim_gradient`).
"""

from dataclasses import dataclass, replace
from typing import Optional, Protocol

from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.guidance import Command, GuidanceConfig, LoopSwitchingGuidance
from srcseek_ros.core.methods.esc import EscConfig, ExtremumSeeking
from srcseek_ros.core.methods.fim_gradient import FimGradient, FimGradientConfig
from srcseek_ros.core.methods.gdts import GdtsConfig, GradientDirectionTurnSwitching
from srcseek_ros.core.methods.mts import MaximaTurnSwitching, MtsConfig
from srcseek_ros.core.unicycle import Pose2D

METHODS = ('switched_turn', 'mts', 'gdts', 'esc', 'fim_gradient')
# Methods that steer by a source estimate (the batch runs the estimator only for these).
ESTIMATING = ('switched_turn', 'fim_gradient')
# Methods whose commands change at switching points (the node publishes them).
SWITCHING = ('switched_turn', 'mts', 'gdts')


class GuidanceMethod(Protocol):
    """What the batch simulator and the guidance node call on a method."""

    state: str
    loop: int
    turn_sign: int
    stop_reason: str

    def reset(self) -> None:
        """Start over where the agent is."""

    def observe(self, z: float, t: Optional[float] = None) -> None:
        """Take in a reading made at the latest pose given to ``step``."""

    def set_estimate(self, position: tuple, trace_p: float, **_more) -> None:
        """Take in the latest source estimate and ``tr(P)``."""

    def step(self, t: float, pose: Pose2D, dt: float) -> Command:
        """Command for the next ``dt`` seconds."""

    @property
    def converged(self) -> bool:
        """Whether the method's stopping rule has fired."""


@dataclass(frozen=True)
class PeerConfigs:
    """Each peer's own settings (the unicycle bounds are taken from the guidance config)."""

    mts: MtsConfig = MtsConfig()
    gdts: GdtsConfig = GdtsConfig()
    esc: EscConfig = EscConfig()
    fim_gradient: FimGradientConfig = FimGradientConfig()


def uses_estimate(name: str) -> bool:
    """Whether method ``name`` steers by the source estimate."""
    return name in ESTIMATING


def has_switching_points(name: str) -> bool:
    """Whether method ``name`` has switching points (loop boundaries)."""
    return name in SWITCHING


def make_method(name: str, field: GaussianField, config: GuidanceConfig,
                peers: Optional[PeerConfigs] = None) -> GuidanceMethod:
    """Build method ``name`` on ``field`` within the bounds of ``config`` (speed, turn rate)."""
    peers = peers or PeerConfigs()
    if name == 'switched_turn':
        return LoopSwitchingGuidance(field, config)
    bounds = {'speed': config.speed, 'turn_rate': config.turn_rate,
              'initial_turn': config.initial_turn}
    if name == 'mts':
        return MaximaTurnSwitching(replace(peers.mts, **bounds))
    if name == 'gdts':
        return GradientDirectionTurnSwitching(replace(peers.gdts, **bounds), field)
    if name == 'esc':
        return ExtremumSeeking(replace(peers.esc, **bounds))
    if name == 'fim_gradient':
        return FimGradient(field, replace(peers.fim_gradient, **bounds))
    raise ValueError(f'guidance method must be one of {METHODS}, got {name!r}')
