# trainer parameters (defaults). Use with:
#   python -m tp_gmm_nodes.trainer --ros-args --params-file config/trainer.yaml
# They can be changed at run time (ros2 param set /trainer <name> <value>); a training uses
# the values of the moment it is called. Floating-point parameters need a decimal point.
trainer:
  ros__parameters:
    bag_dir: bags                          # relative to data_root, or absolute (inside data_root)
    data_root: "."                         # relative to the working directory
    output_path: models/tp_gmm_model.npz   # relative to data_root, or absolute (inside data_root)
    model_type: TPGMM                      # TPGMM | GPRTrajectoryModels | MultiStreamGMR | ParametricGMM
    n_components: 0                        # K; 0 = choose K by selection_criterion among k_candidates
    selection_criterion: cv                # cv (cross-validation, poses too) | bic (TPGMM, poses)
    cv_folds: -1                           # -1 auto (leave-one-out up to 10 demos, 5 folds above) | 0 leave-one-out | k
    n_jobs: 1                              # fits at once (joblib processes); -1 one per core
    k_candidates: [2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
    retrieval: lqt                         # lqt | product-gmr | gmr-product | model: cv reproduces with it (serve with the same)
    # Task frames, in the model's frame order: '' = the fixed robot base; modes start | latest.
    # The dough task; a task of your own, e.g. frame_names: [robot, object, target],
    # frame_topics: ["", /object/pose, /target/pose], frame_modes: [start, start, start].
    frame_names: [robot, dough]
    frame_topics: ["", /dough/pose]
    frame_modes: [start, start]
    tool_pose_topic: /wam/tool_pose
    pose_type: geometry_msgs/msg/PoseStamped   # or PoseWithCovarianceStamped, TransformStamped
    frame_pose_type: ""                    # type of every frame topic; empty: same as pose_type
    learn_orientation: false               # true: [t, x, y, z, qx, qy, qz, qw], a PoseTPGMM
    covariance_type: time_coupled          # time_coupled | full (PoseTPGMM only)
    time_source: header                    # header | bag
    resample_rate: 50.0                    # Hz; 0.0 keeps every recorded pose
    min_datapoints: 100
    min_demo_datapoints: 10
    min_demonstrations: 2
    max_duration_ratio: 3.0                # 0.0 disables the duration check
    skip_bad_bags: true
    use_incomplete_bags: false
    reg_covar: 1.0e-06
    max_iter: 200
    tol: 0.0001
    init: time                             # time | kmeans
    random_seed: 0
    log_every: 10                          # log EM progress every N iterations
    fold_in_bag: ''                        # the bag ~/fold_in adds to the model
