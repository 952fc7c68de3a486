# The TP-GMM suite on a full ROS 2 Jazzy install (apt packages, rosdep, colcon), the way it
# runs next to a real robot; `make` in the repository uses PyPI wheels instead.
#
#   docker build -f docker/Dockerfile -t tp-gmm-suite .        # from the repository root
#   docker run --rm -v "$PWD/results:/data/results" tp-gmm-suite   # the demo, headless
#
# The image holds the workspace built in /ws/install and the shipped demonstrations in
# /data/bags/sample; /data is the data root (bags/, models/, results/). Library versions are
# Ubuntu 24.04's (numpy 1.26.4, scipy 1.11.4, OpenCV 4.6.0, matplotlib 3.6.3): `make
# test-noble` runs the test suite with them (docker/README.md).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONUNBUFFERED=1

# What rosdep resolves from the package.xml files (rclpy, launch, numpy, OpenCV, ...), plus
# the mcap storage plugin and `ros2 bag` (so that `ros2 bag info` reads the suite's bags), and
# what building PyBullet needs (python3-dev, python3-wheel: pip's bdist_wheel).
COPY ros_ws/src /ws/src
RUN apt-get update \
    && rosdep update --rosdistro jazzy \
    && rosdep install --rosdistro jazzy --from-paths /ws/src --ignore-src -y \
    && apt-get install -y --no-install-recommends \
         python3-pip python3-dev python3-wheel python3-setuptools \
         ros-jazzy-rosbag2-storage-mcap ros-jazzy-ros2bag \
    && rm -rf /var/lib/apt/lists/*

# Not packaged for apt: PyBullet (simulator), rosbags (bag reading and writing without rclpy)
# and foxglove-sdk (the live view), pinned as in requirements.txt. PyBullet has no wheel for
# CPython 3.12, so pip compiles it. --no-build-isolation: its setup.py then imports the
# system numpy (from rosdep) and builds numpy support in; in pip's isolated build environment
# it finds no numpy and builds without, and a 640x480 camera frame costs ~4x (121 ms instead
# of 27 ms, the simulator at 0.50x real time instead of 1.66x). The build fails here if numpy
# support is missing. Expect ~4-5 min on 2 free cores, ~2 min on 8: the compile took 7 min of
# CPU (measured, docker/README.md) and runs 2 compilers per core.
RUN pip3 install --no-cache-dir --break-system-packages --no-build-isolation pybullet==3.2.7 \
    && python3 -c 'import pybullet; assert pybullet.isNumpyEnabled(), "PyBullet lacks numpy"' \
    && pip3 install --no-cache-dir --break-system-packages rosbags==0.11.9 foxglove-sdk==0.30.3

WORKDIR /ws
RUN source /opt/ros/jazzy/setup.bash && colcon build --event-handlers console_direct+

COPY bags/sample /data/bags/sample
COPY LICENSE /ws/LICENSE
COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
WORKDIR /data
# The entrypoint execs the command, so the executable below is PID 1 and gets docker stop's
# signal itself. The demo stops on SIGINT (as on Ctrl-C: it stops its nodes, closing a bag
# being recorded); compose.yaml sets SIGTERM for the node containers.
ENTRYPOINT ["/entrypoint.sh"]
STOPSIGNAL SIGINT
# Every node its own process, started by the operator script (see docker/compose.yaml for
# one container per node instead).
CMD ["/ws/install/tp_gmm_examples/lib/tp_gmm_examples/demo_pipeline"]
