"""The whole pipeline on a full ROS 2 Jazzy install (no ``ros2 launch`` in the PyPI setup).

    ros2 launch tp_gmm_nodes pipeline.launch.py                 # with the simulated WAM
    ros2 launch tp_gmm_nodes pipeline.launch.py use_sim:=false  # a real driver provides the topics

Starts ``wam_sim`` (when ``use_sim``), ``dough_detector``, ``demo_recorder``, ``trainer`` and
``reproducer`` with the parameter files of ``share/<pkg>/config``. Drive it with the
services (``/demo_recorder/start|stop``, ``/wam_sim/teach``, ``/trainer/train``,
``/reproducer/start|stop``) or with ``ros2 run tp_gmm_examples demo_pipeline --attach``.
Without ``ros2 launch``: ``python -m tp_gmm_examples.demo_pipeline`` starts the same processes.

``wam_sim_bridge`` is needed only with ``use_sim:=true``: every package share directory is
found by a ``FindPackageShare`` substitution, which ``ros2 launch`` resolves when the action
that uses it runs, so on a robot PC built with ``colcon build --packages-up-to tp_gmm_nodes``
this file (and ``real_robot.launch.py``) works without the simulator package.
"""
import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from tp_gmm_nodes.launching import NODE_ENVIRONMENT


def _config(name):
    """``share/tp_gmm_nodes/config/<name>``, looked up when the node starts."""
    return PathJoinSubstitution([FindPackageShare('tp_gmm_nodes'), 'config', name])


def generate_launch_description():
    use_sim = LaunchConfiguration('use_sim')
    data_root = LaunchConfiguration('data_root')
    args = [
        DeclareLaunchArgument(
            'use_sim', default_value='true',
            description='start the simulated WAM (false: a real driver provides its topics)'),
        DeclareLaunchArgument(
            'data_root', default_value=os.getcwd(),
            description='folder under which bags/ and models/ are read and written'),
        DeclareLaunchArgument(
            'use_sim_time', default_value=use_sim,
            description='the four nodes follow /clock (the simulator publishes it)'),
    ]
    sim = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(PathJoinSubstitution(
            [FindPackageShare('wam_sim_bridge'), 'launch', 'wam_sim.launch.py'])),
        condition=IfCondition(use_sim))
    sim_time = {'use_sim_time': LaunchConfiguration('use_sim_time')}

    def node(executable, config, extra=None):
        return Node(package='tp_gmm_nodes', executable=executable, name=executable,
                    output='screen', emulate_tty=True,
                    parameters=[_config(config), sim_time, extra or {}], sigterm_timeout='10',
                    additional_env=NODE_ENVIRONMENT)      # one BLAS thread (see launching)

    nodes = [
        node('dough_detector', 'dough_detector.yaml'),
        node('demo_recorder', 'demo_recorder.yaml', {'data_root': data_root}),
        node('trainer', 'trainer.yaml', {'data_root': data_root}),
        node('reproducer', 'reproducer.yaml'),
    ]
    return LaunchDescription(args + [sim] + nodes)
