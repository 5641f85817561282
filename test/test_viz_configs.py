"""The committed RViz config and Foxglove layout name only documented topics and types."""

import importlib
import json
from pathlib import Path
import re

import yaml

ROOT = Path(__file__).resolve().parent.parent
VIZ = ROOT / 'config' / 'viz'
MSG_DOCS = (ROOT / 'msg_docs' / 'README.md').read_text(encoding='utf-8')
# What each RViz display class subscribes to.
RVIZ_TYPES = {
    'rviz_default_plugins/Odometry': 'nav_msgs/Odometry',
    'rviz_default_plugins/PoseWithCovariance': 'geometry_msgs/PoseWithCovarianceStamped',
    'rviz_default_plugins/MarkerArray': 'visualization_msgs/MarkerArray',
    'rviz_default_plugins/Pose': 'geometry_msgs/PoseStamped',
    'rviz_default_plugins/PointStamped': 'geometry_msgs/PointStamped',
}


def documented_topics():
    """``{topic: (type cell, content cell)}`` of msg_docs' topic table."""
    rows = {}
    for line in MSG_DOCS.splitlines():
        m = re.match(r'^\| `([^`]+)` \| ([^|]+) \|(.*)$', line)
        if m and '/' in m.group(2):
            rows[m.group(1)] = (m.group(2), m.group(3))
    return rows


def _doc(topic: str):
    rows = documented_topics()
    name = topic if topic in rows else topic.lstrip('/')
    assert name in rows, f'{topic} is not in msg_docs/README.md'
    return rows[name]


def test_rviz_config_displays_documented_topics_with_their_types():
    doc = yaml.safe_load((VIZ / 'srcseek.rviz').read_text(encoding='utf-8'))
    manager = doc['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == 'odom'
    shown = []
    for display in manager['Displays']:
        if 'Topic' not in display:
            continue
        topic, cls = display['Topic']['Value'], display['Class']
        assert cls in RVIZ_TYPES, cls
        type_cell, _ = _doc(topic)
        assert RVIZ_TYPES[cls] in type_cell, (topic, RVIZ_TYPES[cls], type_cell)
        shown.append(topic)
    assert {'/odom', '/estimate', '/estimate/markers', '/guidance/markers',
            '/guidance/switch_point'} <= set(shown)


def _paths(node):
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ('value', 'topicPath') and isinstance(value, str):
                yield value
            else:
                yield from _paths(value)
    elif isinstance(node, list):
        for value in node:
            yield from _paths(value)


def test_foxglove_layout_names_documented_topics_and_fields():
    layout = json.loads((VIZ / 'srcseek_foxglove.json').read_text(encoding='utf-8'))
    panels = layout['configById']
    three_d = [v for k, v in panels.items() if k.startswith('3D!')]
    assert three_d and three_d[0]['followTf'] == 'odom'
    topics = set(three_d[0]['topics'])
    for topic in topics:
        _doc(topic)
    for path in _paths(panels):
        topic, _, field = path.partition('.')
        type_cell, content = _doc(topic)
        leaf = re.split(r'[.\[]', field)[0] if field else ''
        if leaf:
            pkg, name = re.search(r'(\w+_msgs)/(\w+)', type_cell).groups()
            fields = getattr(importlib.import_module(f'{pkg}.msg'), name)
            assert leaf in fields.get_fields_and_field_types(), (path, f'{pkg}/{name}')
    # every panel in the layout tree exists

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node['first']) + leaves(node['second'])
    assert set(leaves(layout['layout'])) == set(panels)
    assert {'/odom', '/estimate', '/estimate/markers', '/guidance/markers'} <= topics
