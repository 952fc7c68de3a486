# live_view parameters (defaults). Use with:
#   python -m tp_gmm_nodes.live_view --ros-args --params-file config/live_view.yaml
# Every parameter is read at start-up. Floating-point parameters need a decimal point.
live_view:
  ros__parameters:
    frame_names: [robot, dough]
    frame_topics: ['', /dough/pose]
    frame_modes: [start, start]
    host: 127.0.0.1
    port: 8765
    rate: 10.0
    mcap_path: ''
    data_root: .
    base_frame: wam_base
    model_topic: /tp_gmm/model
    products_topic: /tp_gmm/products
    path_topic: /tp_gmm/path
    status_topic: /reproducer/status
    tool_pose_topic: /wam/tool_pose
    command_topic: /wam/impedance_command
    joint_states_topic: /wam/joint_states
    urdf_path: ''
    object_size_topic: /dough/size
    object_frame: dough
    n_std: 1.0
    stiffness_scale: 5.0e-05
    axis_length: 0.1
    trail_seconds: 20.0
    trail_rate: 50.0
    duration: 0.0
    message_backlog: 256
    niceness: 10
