# cartesian_adapter parameters (defaults). Use with:
#   python -m tp_gmm_nodes.cartesian_adapter --ros-args --params-file config/cartesian_adapter.yaml
# `python -m tp_gmm_nodes.cartesian_adapter --help` describes each one. The defaults drive fzi
# cartesian_controllers' CartesianComplianceController named cartesian_compliance_controller;
# flavour: franka_example drives franka's cartesian_impedance_example_controller.
cartesian_adapter:
  ros__parameters:
    flavour: fzi_compliance
    command_topic: /wam/impedance_command
    controller: ''
    target_topic: ''
    frame_id: wam_base
    compliance_frame: attractor
    default_rotational_stiffness: 40.0
    parameter_rate: 10.0
    parameter_tolerance: 0.02
