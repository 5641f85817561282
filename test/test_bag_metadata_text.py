"""metadata.yaml is written by libyaml's emitter where PyYAML has it: the same text."""

import yaml

from srcseek_ros.bag.writer import BagWriter, OfferedQos


def test_metadata_text_is_what_safe_dump_writes(tmp_path):
    """The faster emitter changes no byte of metadata.yaml (readers match it exactly)."""
    with BagWriter(tmp_path / 'bag', custom_data={'k': '{"odom": "/odom"}'}) as bag:
        bag.add_topic('/odom', 'nav_msgs/msg/Odometry', [OfferedQos(depth=50)])
        bag.add_topic('/cmd_vel', 'geometry_msgs/msg/Twist', [OfferedQos(depth=1)])
        for i in range(5):
            bag.write('/cmd_vel', b'\0\1\0\0' + bytes(48), 1_000_000_000 + i)
        bag.flush()
        text = (tmp_path / 'bag' / 'metadata.yaml').read_text(encoding='utf-8')
        doc = yaml.safe_load(text)
        assert doc['rosbag2_bagfile_information']['message_count'] == 5
        assert text == yaml.safe_dump(doc, sort_keys=False, default_flow_style=False)
    text = (tmp_path / 'bag' / 'metadata.yaml').read_text(encoding='utf-8')
    assert text == yaml.safe_dump(yaml.safe_load(text), sort_keys=False,
                                  default_flow_style=False)
