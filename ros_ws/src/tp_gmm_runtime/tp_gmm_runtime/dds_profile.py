"""The Fast DDS profile every node of the suite loads for its own process (no ROS import).

rmw_fastrtps sends a service response only once the response writer has matched the caller's
response reader, and waits for that at most the writer's ``max_blocking_time`` (100 ms by
default): on a starved host discovery is later than that, and the answer was dropped
(``failed to send response (timeout): client will not receive response``). The suite's
profile ``config/fastdds_services.xml`` raises it for every service (the publisher profile
named ``service``, which rmw_fastrtps reads for services: ros2/rmw_fastrtps#704) to
:data:`SERVICE_MAX_BLOCKING_S`. A response whose caller never matches then holds that
executor thread up to that long (the caller vanished, or its QoS cannot match).

:func:`use_node_profile` points ``FASTRTPS_DEFAULT_PROFILES_FILE`` at it before
``rclpy.init`` (:func:`tp_gmm_runtime.node_runtime.run_node` calls it for every node). A node
that needs more (``wam_sim``: an 8 MiB shared-memory segment for camera images) gives its own
profile file: Fast DDS reads one file, so the two are merged into one, written once into a
cache folder. Nothing is set when the RMW is not Fast DDS, when a profile file is set
already (that file should then hold the ``service`` profile too), or with
``TP_GMM_FASTDDS_PROFILE=0``.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import MutableMapping
from pathlib import Path

__all__ = ['PROFILE_VARIABLES', 'SERVICES_PROFILE', 'SERVICE_MAX_BLOCKING_S', 'profile_file',
           'services_profile', 'use_node_profile']

SERVICES_PROFILE = 'config/fastdds_services.xml'
"""The suite's profile, relative to the package folder (source tree or ``share/``)."""
SERVICE_MAX_BLOCKING_S = 5.0
"""How long a service waits for the caller's response reader (the profile's value)."""
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
"""The environment variables Fast DDS 2 and 3 read a profile file from."""
_FAST_DDS = ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')
_NS = 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'


def services_profile() -> Path:
    """The suite's profile file, in the source tree or in ``share/tp_gmm_runtime``."""
    here = Path(__file__).resolve().parent
    candidates = [here.parent / SERVICES_PROFILE]
    # colcon install: <prefix>/lib/pythonX.Y/site-packages/tp_gmm_runtime -> <prefix>/share/...
    candidates += [p / 'share' / 'tp_gmm_runtime' / SERVICES_PROFILE for p in here.parents]
    for path in candidates:
        if path.is_file():
            return path
    raise FileNotFoundError(f'{SERVICES_PROFILE} of tp_gmm_runtime is in neither the source tree '
                            'nor share/tp_gmm_runtime')


def _merged(base: Path, extra: Path) -> bytes:
    """The profiles of ``base`` and then of ``extra`` in one document."""
    ET.register_namespace('', _NS)
    tree = ET.parse(base)
    profiles = tree.getroot().find(f'{{{_NS}}}profiles')
    more = ET.parse(extra).getroot().find(f'{{{_NS}}}profiles')
    if profiles is None or more is None:
        raise ValueError(f'{base} and {extra} must each hold a <profiles> element')
    profiles.extend(list(more))
    return ET.tostring(tree.getroot(), encoding='utf-8', xml_declaration=True)


def profile_file(extra: str | os.PathLike[str] | None = None) -> Path:
    """The file a node loads: the suite's profile, or it merged with ``extra``'s profiles
    (written once, atomically, into ``<tmp>/tp_gmm_runtime_<uid>/``, named by its content)."""
    base = services_profile()
    if extra is None:
        return base
    data = _merged(base, Path(extra))
    folder = Path(tempfile.gettempdir()) / f'tp_gmm_runtime_{os.getuid()}'
    folder.mkdir(exist_ok=True)
    path = folder / f'fastdds_{Path(extra).stem}_{hashlib.sha256(data).hexdigest()[:12]}.xml'
    if not path.is_file():
        fd, tmp = tempfile.mkstemp(dir=folder, suffix='.tmp')
        with os.fdopen(fd, 'wb') as f:
            f.write(data)
        os.replace(tmp, path)
    return path


def use_node_profile(extra: str | os.PathLike[str] | None = None,
                     environ: MutableMapping[str, str] | None = None) -> str | None:
    """Point Fast DDS at :func:`profile_file` for this process; must run before
    ``rclpy.init``. Returns the file it set, or None (see the module docstring)."""
    env = os.environ if environ is None else environ
    if env.get('TP_GMM_FASTDDS_PROFILE', '1') == '0':
        return None
    if env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') not in _FAST_DDS:
        return None
    if any(env.get(name) for name in PROFILE_VARIABLES):
        return None
    path = str(profile_file(extra))
    env['FASTRTPS_DEFAULT_PROFILES_FILE'] = path
    return path
