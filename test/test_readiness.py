"""The start-up readiness table: required pairs, reports, what is still unmatched."""

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
import pytest

from srcseek_ros.nodes.readiness import (format_pairs, MatchTable, parse_pairs,
                                         PUBLISHER_KEY, ReadinessError, relative_topic)


def test_pairs_round_trip_and_bad_items_are_refused():
    pairs = parse_pairs(' measurement>estimator, odom>field,,/clock>recorder ')
    assert pairs == [('measurement', 'estimator'), ('odom', 'field'), ('/clock', 'recorder')]
    assert parse_pairs(format_pairs(pairs)) == pairs
    assert parse_pairs('') == []
    for bad in ('measurement', 'odom>', '>field'):
        with pytest.raises(ReadinessError, match='is not TOPIC>NODE'):
            parse_pairs(bad)


def test_unmatched_names_missing_reports_and_zero_counts():
    table = MatchTable()
    pairs = parse_pairs('measurement>estimator,odom>estimator,odom>field')
    assert table.unmatched(pairs) == [
        'measurement -> estimator (no report from estimator)',
        'odom -> estimator (no report from estimator)', 'odom -> field (no report from field)']
    table.on_status(DiagnosticStatus(name='estimator', values=[
        KeyValue(key='measurement', value='1'), KeyValue(key='odom', value='0')]))
    assert table.unmatched(pairs) == ['odom -> estimator', 'odom -> field (no report from field)']
    table.on_status(DiagnosticStatus(name='estimator', values=[
        KeyValue(key='measurement', value='1'), KeyValue(key='odom', value='2')]))
    table.update('field', {'odom': 1})
    assert table.unmatched(pairs) == []
    table.on_status(DiagnosticStatus(name='field', values=[KeyValue(key='odom', value='x')]))
    assert table.unmatched(pairs) == ['odom -> field']


def test_topics_are_reported_relative_to_the_namespace():
    assert relative_topic('/a1/odom', '/a1') == 'odom'
    assert relative_topic('/odom', '/') == 'odom'
    assert relative_topic('/clock', '/a1') == '/clock'
    assert relative_topic('/a1/guidance/state', '/a1/') == 'guidance/state'


def test_a_publisher_must_match_as_many_readers_as_the_pairs_name():
    """The writer side: a reader matched its writer, but the writer not yet every reader."""
    table = MatchTable()
    pairs = parse_pairs('estimate>guidance,estimate>recorder,odom>field')
    table.update('guidance', {'estimate': 1})
    table.update('recorder', {'estimate': 1})
    table.update('field', {'odom': 1})
    assert table.unmatched(pairs) == []  # no publisher reported: the reader side alone
    table.update('estimator', {'measurement': 1, PUBLISHER_KEY + 'estimate': 1})
    assert table.unmatched(pairs) == [
        'estimate from estimator (its publisher matched 1 of 2 readers)']
    table.update('estimator', {'measurement': 1, PUBLISHER_KEY + 'estimate': 2,
                               PUBLISHER_KEY + 'estimate/markers': 0})
    assert table.unmatched(pairs) == []  # a topic no pair names is not waited for
    table.on_status(DiagnosticStatus(name='plant', values=[
        KeyValue(key=PUBLISHER_KEY + 'odom', value='0')]))
    assert table.unmatched(pairs) == ['odom from plant (its publisher matched 0 of 1 readers)']


@pytest.mark.ros
def test_a_node_reports_its_publishers_and_subscriptions(in_process_ros):
    """Both sides, relative to the namespace, without rclpy's own /rosout and parameters."""
    import rclpy
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from srcseek_ros.nodes.readiness import matched_counts

    rclpy.init()
    try:
        node = rclpy.create_node('readiness_probe', namespace='/a1')
        node.create_publisher(PoseWithCovarianceStamped, 'estimate', 10)
        node.create_subscription(PoseWithCovarianceStamped, 'estimate', lambda m: None, 10)
        node.create_publisher(PoseWithCovarianceStamped, '/elsewhere', 10)
        counts = {}
        for _ in range(100):  # the node's own writer and reader match each other
            counts = matched_counts(node)
            if counts.get('estimate') and counts.get(PUBLISHER_KEY + 'estimate'):
                break
            rclpy.spin_once(node, timeout_sec=0.1)
        assert counts == {'estimate': 1, PUBLISHER_KEY + 'estimate': 1,
                          PUBLISHER_KEY + '/elsewhere': 0}
        node.destroy_node()
    finally:
        rclpy.shutdown()
