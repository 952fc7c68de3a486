# reproducer parameters (defaults). Use with:
#   python -m tp_gmm_nodes.reproducer --ros-args --params-file config/reproducer.yaml
# `python -m tp_gmm_nodes.reproducer --help` describes each one.
# The dough task: frames robot (fixed base) and dough (/dough/pose); position-only models
# get the tool orientation from the dough axis; pose models (PoseTPGMM) command the
# retrieved one (orientation: auto). The node README shows a three-frame configuration.
reproducer:
  ros__parameters:
    frame_names: ["robot", "dough"]         # Names of the task frames, in the model's frame order (one entry per frame; frame_topics and frame_modes are parallel lists).
    frame_topics: ["", "/dough/pose"]       # Pose topic of each task frame; '' = the fixed robot base frame (A = I, b = 0).
    frame_modes: ["start", "start"]         # Per frame: 'start' (one pose per demonstration: the latest at or before its start, else the first) or 'latest' (per datapoint, the latest pose at or before it); the reproducer always uses the latest pose.
    model_path: ""                          # model file to load at start-up (empty: wait for the model topic)
    model_topic: "/tp_gmm/model"            # topic carrying model files (std_msgs/UInt8MultiArray, transient local)
    frame_status_topic: "/dough/status"     # status of the detector giving the frames (std_msgs/String, 'tracking' / 'lost: ...'): a lost report is logged; '' = none
    tool_pose_topic: "/wam/tool_pose"       # measured tool pose from the robot driver (where a movement starts; liveness of the driver)
    command_topic: "/wam/impedance_command" # impedance command to the driver (impedance_v2, 33 values)
    mode_topic: "/wam/mode"                 # driver mode switch ('impedance' / 'hold')
    base_frame: "wam_base"                  # frame of every published pose, path and marker
    control_rate: 200.0                     # rate of retrieval steps and impedance commands while moving (Hz)
    duration: 0.0                           # movement duration (s); 0 = from the model (longest demonstration)
    retrieval: "lqt"                        # how the movement is retrieved: 'lqt' (optimal control: the products' Gaussians tracked with a double or triple integrator and max_attractor_speed inside the optimisation, re-planned when a frame moves; every model), 'product-gmr' (the paper's Eq. 5 products, then GMR), 'gmr-product' (GMR in each frame, then the product; TP-GMM) or 'model' (a baseline's own GMR)
    lqt_order: 2                            # 'lqt': 2 (double integrator, acceleration cost) or 3 (triple, jerk cost)
    lqt_control_weight: 3.0                 # 'lqt': weight of the control cost of the position against the tracking of the retrieved precision (s^4 per 1/m^2 for order 2): larger is smoother and follows imprecise phases less; 3 keeps fast precise strokes (the dough), 3000 smooths slow hand-overs (the place task; docs/retrieval.md)
    lqt_rotation_control_weight: 300.0      # 'lqt': the same for the orientation of pose models (s^4 per 1/rad^2)
    lqt_rate: 50.0                          # 'lqt': knots per second of the plan (the control loop interpolates)
    max_angular_speed: 2.0                  # the commanded tool orientation turns at most this fast (rad/s): 'lqt' plans a pose model's orientation within 95 % of it, and it bounds the feed-forward angular velocity
    orientation: "auto"                     # commanded tool orientation: 'model' (the retrieved one: pose models only), 'frame_axis' (orientation_frame turned by pi about its x axis: tool z down, tool y along the frame's y, the rolling pin along the dough's major axis) or 'auto' ('model' for pose models, 'frame_axis' for position-only ones)
    orientation_frame: "dough"              # task frame the 'frame_axis' orientation follows ('' = none: then only pose models are served)
    floor_frame: "dough"                    # task frame whose origin height sets a floor: the attractor stays pin_radius - max_penetration above it (the dough's top); '' = no floor but z_min
    z_min: 0.0                              # the attractor never goes below this height in base_frame (m): the worktop
    start_blend_duration: 1.5               # a movement starts at the measured tool pose: with a GMR retrieval the offset to the retrieved start is blended out over this many seconds (lengthened so that the blend adds at most half of max_attractor_speed; 0 = no blend, start at the retrieved start); 'lqt' plans from the measured position, and blends only an orientation taken from a frame's axes over this time (0 = none)
    stiffness_scale: 0.01                   # stiffness per unit of retrieved precision (N/m per 1/m^2)
    stiffness_min: 300.0                    # lower bound of the stiffness eigenvalues (N/m): keeps the pin tracking along directions the demonstrations varied in (friction on the dough)
    stiffness_max: 2000.0                   # upper bound of the stiffness eigenvalues (N/m)
    rotational_stiffness_scale: 0.1     # rotational stiffness per unit of retrieved rotational precision, pose models (N m/rad per 1/rad^2; body-frame rotation vectors)
    rotational_stiffness_min: 5.0       # lower bound of the rotational stiffness eigenvalues (N m/rad)
    rotational_stiffness_max: 60.0      # upper bound of the rotational stiffness eigenvalues (N m/rad)
    rotational_stiffness: 40.0          # isotropic rotational stiffness when the orientation is not retrieved (position-only models, orientation 'frame_axis') (N m/rad)
    damping_ratio: 1.0                  # damping ratio commanded to the driver (1 = critical on every mode)
    max_attractor_speed: 0.5                # the commanded attractor moves at most this fast (m/s): 'lqt' plans within 95 % of it, a GMR retrieval is clipped to it
    pin_radius: 0.03                        # rolling-pin radius (m): with a floor_frame, the tool point rolls this high above its origin (the dough surface)
    max_penetration: 0.005                  # the attractor never goes more than this (m) below the floor_frame height
    driver_timeout: 0.3                     # no tool pose for this long (s): stop commanding, pause the movement
    frame_timeout: 1.0                      # no pose of a task frame for this long (s) while moving: warn naming the frame, keep its last valid pose
    position_threshold: 0.001               # a frame moving less than this (m) keeps the current products
    angle_threshold_deg: 0.5                # a frame rotating less than this (deg) keeps the current products
    path_steps: 100                         # points of the published planned path
    visualisation_rate: 10.0                # highest rate of marker and path updates (Hz); they run on their own thread and never delay the products
    use_clock: "ros"                        # time base of the movement: 'ros' (node clock, follows use_sim_time) or 'wall'
    realtime_priority: 0                    # SCHED_FIFO priority (1-99) of every thread of the node, so that on a loaded machine products and commands never wait for other processes (needs root, CAP_SYS_NICE or an rtprio limit); 0 = ordinary scheduling
