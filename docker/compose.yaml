# One container per node, as the nodes would spread over the machines of a robot cell.
#
#   docker compose -f docker/compose.yaml up --build            # everything on this host
#   docker compose -f docker/compose.yaml run --rm operator     # teach, train, reproduce
#
# DDS discovery: every node of the cell uses the same ROS_DOMAIN_ID. On one host, host
# networking and a shared IPC namespace let Fast DDS use shared memory (the camera images
# are ~0.9 MB each). Across machines: run a subset of the services on each machine with the
# same ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (the default) when they share a
# subnet with multicast, or ROS_STATIC_PEERS="<ip-a>;<ip-b>" when multicast is blocked.
# Over a network, keep the camera node next to the detector (or lower camera_width/height):
# full-size best-effort images are large.
#
# Real robot: drop the wam_sim service and start your WAM driver (or an adapter) providing
# the topics of ros_ws/src/wam_sim_bridge/README.md ("Swapping the simulator for a real WAM").

x-node: &node
  image: tp-gmm-suite
  build:
    context: ..
    dockerfile: docker/Dockerfile
  network_mode: host
  ipc: host
  environment:
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-42}"
    ROS_AUTOMATIC_DISCOVERY_RANGE: "${ROS_AUTOMATIC_DISCOVERY_RANGE:-SUBNET}"
    ROS_STATIC_PEERS: "${ROS_STATIC_PEERS:-}"
  volumes:
    - ../bags:/data/bags
    - ../models:/data/models
    - ../results:/data/results
  restart: "no"

services:
  wam_sim:
    <<: *node
    command: ["ros2", "run", "wam_sim_bridge", "wam_sim", "--ros-args",
              "--params-file", "/ws/install/wam_sim_bridge/share/wam_sim_bridge/config/wam_sim.yaml"]

  dough_detector:
    <<: *node
    command: ["ros2", "run", "tp_gmm_nodes", "dough_detector", "--ros-args",
              "--params-file", "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/dough_detector.yaml"]

  demo_recorder:
    <<: *node
    command: ["ros2", "run", "tp_gmm_nodes", "demo_recorder", "--ros-args",
              "--params-file", "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/demo_recorder.yaml",
              "-p", "data_root:=/data", "-p", "bag_dir:=bags/compose"]

  trainer:
    <<: *node
    command: ["ros2", "run", "tp_gmm_nodes", "trainer", "--ros-args",
              "--params-file", "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/trainer.yaml",
              "-p", "data_root:=/data", "-p", "bag_dir:=bags/compose"]

  # use_sim_time: the movement follows the simulator's /clock (drop it with a real robot).
  reproducer:
    <<: *node
    command: ["ros2", "run", "tp_gmm_nodes", "reproducer", "--ros-args",
              "--params-file", "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/reproducer.yaml",
              "-p", "use_sim_time:=true"]

  # The operator drives the running nodes through their services (teach, record, train,
  # reproduce) and writes results/; it starts no node itself.
  operator:
    <<: *node
    profiles: ["operator"]
    command: ["ros2", "run", "tp_gmm_nodes", "demo_pipeline", "--attach", "--data-root", "/data",
              "--bag-dir", "bags/compose"]
