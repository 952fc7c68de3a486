# demo_recorder parameters (defaults). Use with:
#   python -m tp_gmm_nodes.demo_recorder --ros-args --params-file config/demo_recorder.yaml
#   ros2 run tp_gmm_nodes demo_recorder --ros-args --params-file $(ros2 pkg prefix tp_gmm_nodes)/share/tp_gmm_nodes/config/demo_recorder.yaml
# All of them are read-only: they are fixed when the node starts.
demo_recorder:
  ros__parameters:
    bag_dir: bags                 # relative to data_root, or absolute (inside data_root)
    data_root: "."                # relative to the working directory
    # The dough task's topics. A task of your own needs only its topics here, e.g. the
    # three-frame task: ["/arm/tool_pose", "/fixture/pose", "/target/pose"] (any type of the
    # ROS2_JAZZY typestore; the trainer reads PoseStamped, PoseWithCovarianceStamped and
    # TransformStamped poses), and the same topics in the trainer's tool_pose_topic/frame_topics.
    topics: ["/wam/tool_pose", "/wam/joint_states", "/dough/pose"]
    bag_prefix: demo              # bags are <bag_prefix>_YYYYmmdd_HHMMSS_NNN
    qos_depth: 10000              # KEEP_LAST depth of every subscription (20 s at 500 Hz)
    stop_grace: 3.0               # s a stop waits at most for messages still in flight
    flush_interval: 0.5           # s; a crash loses at most this much of the open bag
    discovery_period: 0.5         # s between looks for publishers of topics not yet subscribed
    record_latched: true          # write the last message of latched topics at each bag start
