"""ament_python package tp_gmm_nodes (colcon build, or pip install -e for development)."""
import os
from glob import glob

from setuptools import find_packages, setup

package_name = 'tp_gmm_nodes'


def share_files(folder):
    """Install every file of a source folder into share/<pkg>/<folder> (globbed, so new files need
    no edit here)."""
    files = [f for f in glob(os.path.join(folder, '**', '*'), recursive=True) if os.path.isfile(f)]
    by_dir = {}
    for f in files:
        by_dir.setdefault(os.path.join('share', package_name, os.path.dirname(f)), []).append(f)
    return sorted(by_dir.items())


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ] + share_files('launch') + share_files('config') + share_files('urdf'),
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='TP-GMM suite maintainers',
    maintainer_email='maintainers@tp-gmm-suite.invalid',
    description='ROS 2 nodes: dough detector, demo recorder, trainer service, reproducer.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'dough_detector = tp_gmm_nodes.dough_detector:main',
            'demo_recorder = tp_gmm_nodes.demo_recorder:main',
            'trainer = tp_gmm_nodes.trainer:main',
            'reproducer = tp_gmm_nodes.reproducer:main',
            'live_view = tp_gmm_nodes.live_view:main',
            'cartesian_adapter = tp_gmm_nodes.cartesian_adapter:main',
        ],
    },
)
