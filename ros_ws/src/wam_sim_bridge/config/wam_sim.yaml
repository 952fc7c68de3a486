# wam_sim parameters (the defaults). Use with:
#   python -m wam_sim_bridge.wam_sim --ros-args --params-file config/wam_sim.yaml
# Every parameter is read at start-up; the dough_* ones can also be set at run time
# (ros2 param set /wam_sim dough_x 0.55) to move or resize the dough.
# Descriptions: ros2 param describe /wam_sim <name>, or the package README.
wam_sim:
  ros__parameters:
    control_rate: 500.0
    real_time: true
    scene: dough
    gui: false
    publish_clock: true
    frame_id: wam_base
    camera_frame_id: camera_optical
    camera_enabled: true
    camera_rate: 15.0
    camera_width: 640
    camera_height: 480
    camera_fov_y: 45.0
    camera_eye: [0.62, 0.0, 1.15]
    camera_target: [0.62, 0.0, 0.0]
    camera_up: [1.0, 0.0, 0.0]
    dough_x: 0.6
    dough_y: 0.0
    dough_yaw: 0.0
    dough_minor: 0.2
    dough_major: 0.3
    dough_thickness: 0.02
    dough_color: [235, 200, 140]
    pin_radius: 0.03
    pin_length: 0.3
    home_joints: [0.0, 0.4161, 0.0, 2.4075, 0.0, 0.318, 0.0]
    place_home_joints: [0.0, 0.3471, 0.0, 2.3272, 0.0, 0.8164, 0.0]
    fixture_pose: [0.5, 0.25, 0.0]
    target_pose: [0.5, -0.25, 0.0]
    object_mass: 0.1
    initial_mode: hold
    command_timeout: 0.2
    hold_stiffness: 600.0
    orientation_stiffness: 40.0
    damping_ratio: 1.0
    null_stiffness: 900.0
    null_damping: 60.0
    max_force: 100.0
    max_moment: 6.0
    friction_compensation: 1.0
    stiffness_min: 10.0
    stiffness_max: 2000.0
    rotational_stiffness_min: 0.5
    rotational_stiffness_max: 100.0
    damping_ratio_min: 0.1
    damping_ratio_max: 2.0
    max_stiffness_rate: 20000.0
    max_rotational_stiffness_rate: 1000.0
    max_command_speed: 1.5
    max_command_angular_speed: 3.0
    workspace_min: [0.2, -0.6, 0.02]
    workspace_max: [0.85, 0.6, 0.8]
    workspace_max_reach: 0.84
    teach_duration: 8.0
    teach_seed: 0
    teach_variability: 1.0
    teacher_stiffness: 500.0
    teacher_damping: 60.0
    teacher_press_force: 4.0
