# The TP-GMM suite on a full ROS 2 Jazzy install (apt packages, rosdep, colcon), the way it
# runs next to a real robot; `make` in the repository uses PyPI wheels instead.
#
#   docker build -f docker/Dockerfile -t tp-gmm-suite .        # from the repository root
#   docker run --rm -v "$PWD/results:/data/results" tp-gmm-suite   # the demo, headless
#
# The image holds the workspace built in /ws/install and the shipped demonstrations in
# /data/bags/sample; /data is the data root (bags/, models/, results/).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1

# What rosdep resolves from the package.xml files, plus launch and the mcap storage plugin
# (so `ros2 bag` reads the suite's bags).
COPY ros_ws/src /ws/src
RUN apt-get update \
    && rosdep update --rosdistro jazzy \
    && rosdep install --rosdistro jazzy --from-paths /ws/src --ignore-src -y \
    && apt-get install -y --no-install-recommends \
         python3-pip ros-jazzy-launch-ros ros-jazzy-rosbag2-storage-mcap ros-jazzy-ros2bag \
    && rm -rf /var/lib/apt/lists/*

# Not packaged for apt: PyBullet (simulator) and rosbags (bag reading/writing without rclpy),
# pinned as in requirements.txt.
RUN pip3 install --no-cache-dir --break-system-packages pybullet==3.2.7 rosbags==0.11.9

WORKDIR /ws
RUN source /opt/ros/jazzy/setup.bash && colcon build --event-handlers console_direct-

COPY bags/sample /data/bags/sample
COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
WORKDIR /data
ENTRYPOINT ["/entrypoint.sh"]
# Every node its own process, started by the operator script (see docker/compose.yaml for
# one container per node instead).
CMD ["ros2", "run", "tp_gmm_nodes", "demo_pipeline"]
