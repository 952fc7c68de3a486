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

# Every command names the node's executable (/ws/install/<pkg>/lib/<pkg>/<exe>, what `ros2 run`
# would find), which the entrypoint execs: the node is the container's PID 1, so
# `docker compose stop` reaches it (SIGTERM: it closes a bag being recorded, exits 0). Not
# `ros2 run`: as PID 1 it ignores SIGTERM and does not forward it, and after the grace
# period the container is SIGKILLed with the node in it (docker/README.md, "Stopping").
#
# use_sim_time: the four nodes follow the simulator's /clock, as pipeline.launch.py sets it
# (drop it, and the wam_sim service, with a real robot).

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
  # The nodes handle SIGTERM (and SIGINT) the same way; the image's STOPSIGNAL is the demo's.
  stop_signal: SIGTERM

services:
  wam_sim:
    <<: *node
    command: ["/ws/install/wam_sim_bridge/lib/wam_sim_bridge/wam_sim", "--ros-args",
              "--params-file",
              "/ws/install/wam_sim_bridge/share/wam_sim_bridge/config/wam_sim.yaml"]

  dough_detector:
    <<: *node
    command: ["/ws/install/tp_gmm_nodes/lib/tp_gmm_nodes/dough_detector", "--ros-args",
              "--params-file",
              "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/dough_detector.yaml",
              "-p", "use_sim_time:=true"]

  demo_recorder:
    <<: *node
    command: ["/ws/install/tp_gmm_nodes/lib/tp_gmm_nodes/demo_recorder", "--ros-args",
              "--params-file",
              "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/demo_recorder.yaml",
              "-p", "use_sim_time:=true", "-p", "data_root:=/data", "-p", "bag_dir:=bags/compose"]

  trainer:
    <<: *node
    command: ["/ws/install/tp_gmm_nodes/lib/tp_gmm_nodes/trainer", "--ros-args",
              "--params-file", "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/trainer.yaml",
              "-p", "use_sim_time:=true", "-p", "data_root:=/data", "-p", "bag_dir:=bags/compose"]

  reproducer:
    <<: *node
    command: ["/ws/install/tp_gmm_nodes/lib/tp_gmm_nodes/reproducer", "--ros-args",
              "--params-file",
              "/ws/install/tp_gmm_nodes/share/tp_gmm_nodes/config/reproducer.yaml",
              "-p", "use_sim_time:=true"]

  # The operator drives the running nodes through their services (teach, record, train,
  # reproduce) and writes results/; it starts no node itself. It stops on SIGINT (Ctrl-C),
  # as the image's default command does.
  operator:
    <<: *node
    profiles: ["operator"]
    stop_signal: SIGINT
    command: ["/ws/install/tp_gmm_examples/lib/tp_gmm_examples/demo_pipeline", "--attach",
              "--data-root", "/data", "--bag-dir", "bags/compose"]
