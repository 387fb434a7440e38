"""The shipped RViz config: it parses and shows what the node and RSP publish."""

import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
RVIZ = ROOT / 'rviz' / 'pt1300.rviz'


def _params():
    return yaml.safe_load((ROOT / 'config' / 'pt1300_node.yaml').read_text(encoding='utf-8'))[
        'dynamics_node'
    ]['ros__parameters']


def _displays():
    config = yaml.safe_load(RVIZ.read_text(encoding='utf-8'))
    manager = config['Visualization Manager']
    return manager, {d['Class']: d for d in manager['Displays']}


def _resolve(name, namespace='/'):
    """ROS 2 name resolution of a topic (no remapping, no ~)."""
    return name if name.startswith('/') else namespace.rstrip('/') + '/' + name


def test_rviz_shows_the_robot_description_of_robot_state_publisher():
    _, displays = _displays()
    model = displays['rviz_default_plugins/RobotModel']
    assert model['Description Source'] == 'Topic'
    topic = model['Description Topic']
    assert _resolve(topic['Value']) == '/robot_description'
    # robot_state_publisher publishes it transient local: a volatile reader would miss it
    assert topic['Durability Policy'] == 'Transient Local'


def test_rviz_shows_the_feedforward_pose_the_node_publishes():
    manager, displays = _displays()
    params = _params()
    pose = displays['rviz_default_plugins/Pose']['Topic']
    assert pose['Value'] == params['pose_topic']
    assert not pose['Value'].startswith('/')  # relative: follows the node's namespace
    assert pose['Reliability Policy'] == 'Reliable' and pose['Durability Policy'] == 'Volatile'
    assert manager['Global Options']['Fixed Frame'] == params['frame_id']


def test_rviz_fixed_frame_is_the_urdf_root():
    manager, _ = _displays()
    root = ET.parse(ROOT / 'urdf' / 'pt1300.urdf').getroot()
    children = {j.find('child').get('link') for j in root.iter('joint')}
    roots = [lk.get('name') for lk in root.iter('link') if lk.get('name') not in children]
    assert roots == [manager['Global Options']['Fixed Frame']]
