"""The Fast DDS profile every node loads (tp_gmm_runtime.dds_profile), without ROS."""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from tp_gmm_runtime.dds_profile import (
    SERVICE_MAX_BLOCKING_S,
    profile_file,
    services_profile,
    use_node_profile,
)

NS = '{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}'


def _service_max_blocking(path: Path) -> float:
    """max_blocking_time (s) of the publisher profile 'service' in a profile file."""
    root = ET.parse(path).getroot()
    [profile] = [p for p in root.iter(f'{NS}publisher') if p.get('profile_name') == 'service']
    limit = profile.find(f'{NS}qos/{NS}reliability/{NS}max_blocking_time')
    return int(limit.findtext(f'{NS}sec')) + int(limit.findtext(f'{NS}nanosec', '0')) * 1e-9


def test_every_node_gets_the_services_profile_unless_another_is_set():
    env = {}
    path = use_node_profile(environ=env)
    assert path == str(services_profile()) == env['FASTRTPS_DEFAULT_PROFILES_FILE']
    assert _service_max_blocking(Path(path)) == SERVICE_MAX_BLOCKING_S > 0.1   # 100 ms default
    for env in ({'FASTRTPS_DEFAULT_PROFILES_FILE': '/x.xml'},
                {'FASTDDS_DEFAULT_PROFILES_FILE': '/x.xml'},
                {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, {'TP_GMM_FASTDDS_PROFILE': '0'}):
        before = dict(env)
        assert use_node_profile(environ=env) is None and env == before


def test_a_node_profile_of_its_own_is_merged_with_the_services_one(tmp_path):
    own = tmp_path / 'own.xml'
    own.write_text('<?xml version="1.0"?>\n<dds xmlns="http://www.eprosima.com/XMLSchemas/'
                   'fastRTPS_Profiles"><profiles><participant profile_name="own" '
                   'is_default_profile="true"><rtps><name>own</name></rtps></participant>'
                   '</profiles></dds>')
    merged = profile_file(own)
    assert merged == profile_file(own)               # written once, named by its content
    root = ET.parse(merged).getroot()
    assert root.tag == f'{NS}dds'                    # one default namespace, as Fast DDS reads it
    assert [p.tag for p in root.find(f'{NS}profiles')] == [f'{NS}publisher',
                                                           f'{NS}participant']
    assert _service_max_blocking(merged) == SERVICE_MAX_BLOCKING_S
    assert 'ns0:' not in merged.read_text()
