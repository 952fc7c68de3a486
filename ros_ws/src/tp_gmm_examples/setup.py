"""ament_python package tp_gmm_examples (colcon build, or pip install -e for development)."""
from setuptools import find_packages, setup

package_name = 'tp_gmm_examples'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'tests']),
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='TP-GMM suite maintainers',
    maintainer_email='maintainers@tp-gmm-suite.invalid',
    description=('The applications of the suite: the dough demo, the worked example of a new '
                 'task, the operator they share, the core library example.'),
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'demo_pipeline = tp_gmm_examples.demo_pipeline:main',
            'example_place = tp_gmm_examples.example_place:main',
        ],
    },
)
