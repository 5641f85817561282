"""StampedHistory: secondaries paired with an estimate by stamp, whatever the order."""

import pytest

from srcseek_ros.core.stamped import StampedHistory


def test_at_gives_the_newest_value_at_or_before_the_stamp():
    h = StampedHistory(4)
    assert h.at(5) is None and h.newest() is None
    for ns in (10, 20, 30):
        assert h.put(ns, f'v{ns}')
    got = (h.at(9), h.at(10), h.at(25), h.at(30), h.at(99))
    assert got == (None, 'v10', 'v20', 'v30', 'v30')
    assert h.newest() == (30, 'v30')


def test_late_values_inside_the_window_are_inserted_in_stamp_order():
    h = StampedHistory(3)
    assert h.put(30, 'c') and h.put(10, 'a') and h.put(20, 'b')
    assert [h.at(t) for t in (10, 20, 30)] == ['a', 'b', 'c'] and len(h) == 3
    assert not h.put(20, 'again'), 'a stamp already held is refused'
    assert not h.put(5, 'too late'), 'older than a full window: refused'
    assert h.put(40, 'd') and h.at(10) is None and h.at(15) is None
    assert h.put(25, 'late') and [h.at(t) for t in (25, 30, 40)] == ['late', 'c', 'd']
    assert h.at(20) is None   # 20 fell out of the 3-deep window when 25 came in


def test_delivery_order_does_not_change_the_pairing():
    stamps = [100, 200, 300, 400, 500]
    in_order, shuffled = StampedHistory(8), StampedHistory(8)
    for ns in stamps:
        in_order.put(ns, ns)
    for ns in (300, 100, 500, 200, 400):
        shuffled.put(ns, ns)
    for t in range(0, 600, 50):
        assert in_order.at(t) == shuffled.at(t)


def test_bad_depth_refused():
    with pytest.raises(ValueError, match='depth must be >= 1'):
        StampedHistory(0)
