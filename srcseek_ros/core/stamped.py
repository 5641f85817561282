"""
The newest few values of a stamped stream, looked up by stamp.

Guidance takes the estimator's position estimate and its secondary topics (field, field
shape, velocity, their sds) on separate subscriptions; over DDS they arrive in any order.
Pairing an estimate with "the latest field received" would hand the core the field of
the previous measurement whenever the field happens to arrive after its estimate (the
estimator publishes the estimate first).  A :class:`StampedHistory` per secondary keeps
the last few by stamp, so the estimate stamped t is paired with the secondary stamped at
or before t - the one the batch simulator hands with it - whatever the delivery order.
"""

from collections import deque
from typing import Any, Deque, Optional, Tuple


class StampedHistory:
    """The last ``depth`` values of one stream, in stamp order (ns)."""

    def __init__(self, depth: int = 8):
        if depth < 1:
            raise ValueError(f'depth must be >= 1, got {depth}')
        self._items: Deque[Tuple[int, Any]] = deque(maxlen=depth)

    def __len__(self) -> int:
        return len(self._items)

    def put(self, ns: int, value: Any) -> bool:
        """
        Keep ``value`` stamped ``ns``; return whether it was kept.

        Not kept: a stamp already held, or one older than every value held once the
        history is full (too late to matter).
        """
        items = self._items
        if items and ns <= items[-1][0]:
            if any(t == ns for t, _ in items) or (len(items) == items.maxlen
                                                  and ns < items[0][0]):
                return False
            # late, but inside the window: insert in stamp order
            kept = sorted([*items, (ns, value)], key=lambda item: item[0])
            items.clear()
            items.extend(kept[-items.maxlen:])
            return True
        items.append((ns, value))
        return True

    def at(self, ns: int) -> Optional[Any]:
        """Return the newest value stamped at or before ``ns`` (None if there is none)."""
        for t, value in reversed(self._items):
            if t <= ns:
                return value
        return None

    def newest(self) -> Optional[Tuple[int, Any]]:
        """Return ``(stamp ns, value)`` of the newest value held, or None."""
        return self._items[-1] if self._items else None
