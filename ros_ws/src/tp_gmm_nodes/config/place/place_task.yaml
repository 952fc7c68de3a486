# The three-frame approach-and-place task (tp_gmm_core.tasks.approach_place) as a configuration
# of the nodes: the worked example of README "A new task: configuring frames". One file for
# the three nodes; each reads its own section and the shared /** one. Use with:
#   python -m tp_gmm_nodes.<node> --ros-args --params-file config/place/place_task.yaml
#   ros2 run tp_gmm_nodes <node> --ros-args --params-file $(ros2 pkg prefix tp_gmm_nodes)/share/tp_gmm_nodes/config/place/place_task.yaml
# `make example-place` (python -m tp_gmm_examples.example_place) runs them with this file, and
# reads the topic names it publishes and listens to from it.
/**:
  ros__parameters:
    # Task frames, in the model's frame order: the fixed robot base, the object the tool
    # approaches and grasps, the target it places the object on. 'start': one pose per
    # demonstration (the objects stand still while the teacher demonstrates).
    frame_names: [robot, fixture, target]
    frame_topics: ["", /fixture/pose, /target/pose]
    frame_modes: [start, start, start]
    tool_pose_topic: /arm/tool_pose          # the tool pose the arm's driver publishes
demo_recorder:
  ros__parameters:
    bag_dir: bags/place
    topics: [/arm/tool_pose, /fixture/pose, /target/pose]
trainer:
  ros__parameters:
    bag_dir: bags/place
    output_path: models/place_model.npz
    learn_orientation: true                  # PoseTPGMM: [t, x, y, z, qx, qy, qz, qw]
    n_components: 10                         # K fixed (cv over K = 2..20 would fit ~100 models)
reproducer:
  ros__parameters:
    command_topic: /arm/impedance_command
    mode_topic: /arm/mode
    base_frame: arm_base                     # frame of the object and target poses
    orientation: model                       # command the learned orientation (pose models only)
    orientation_frame: ""                    # no orientation computed from a frame (the dough's)
    floor_frame: ""                          # no dough to stay above; z_min (the worktop) holds
    frame_status_topic: ""                   # no detector reporting lost frames
    lqt_control_weight: 1000.0               # slow hand-overs through imprecise phases (docs/retrieval.md)
live_view:
  ros__parameters:
    command_topic: /arm/impedance_command
    base_frame: arm_base
    joint_states_topic: ""                   # no arm model: the view draws the tool only
    object_size_topic: ""                    # the fixture and the target are frames only
