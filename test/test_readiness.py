"""The start-up readiness table: required pairs, reports, what is still unmatched."""

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
import pytest

from srcseek_ros.nodes.readiness import (format_pairs, MatchTable, parse_pairs,
                                         ReadinessError, relative_topic)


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
