"""Launch the simulated WAM (full ROS 2 installs; there is no ``ros2 launch`` in the PyPI setup).

    ros2 launch wam_sim_bridge wam_sim.launch.py gui:=false real_time:=true camera_enabled:=true

Without ``ros2 launch``:
``python -m wam_sim_bridge.wam_sim --ros-args --params-file config/wam_sim.yaml``.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description():
    params_file = os.path.join(get_package_share_directory('wam_sim_bridge'), 'config', 'wam_sim.yaml')
    args = [
        DeclareLaunchArgument('params_file', default_value=params_file, description='parameter file of wam_sim'),
        DeclareLaunchArgument('gui', default_value='false', description='open the PyBullet GUI'),
        DeclareLaunchArgument('real_time', default_value='true',
                              description='pace to the wall clock; false: as fast as possible (use_sim_time)'),
        DeclareLaunchArgument('camera_enabled', default_value='true', description='render and publish the camera'),
    ]
    overrides = {name: ParameterValue(LaunchConfiguration(name), value_type=bool)
                 for name in ('gui', 'real_time', 'camera_enabled')}
    node = Node(
        package='wam_sim_bridge',
        executable='wam_sim',
        name='wam_sim',
        output='screen',
        emulate_tty=True,
        parameters=[LaunchConfiguration('params_file'), overrides],
        sigterm_timeout='10',
    )
    return LaunchDescription(args + [node])
