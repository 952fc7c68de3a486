# dough_detector parameters (defaults). Use with:
#   python -m tp_gmm_nodes.dough_detector --ros-args --params-file config/dough_detector.yaml
# `python -m tp_gmm_nodes.dough_detector --help` describes each one. They can be changed at
# run time (ros2 param set /dough_detector <name> <value>); a bad value is refused with the
# reason. Floating-point parameters need a decimal point. HSV is OpenCV's 8-bit HSV
# (H 0-179, S and V 0-255); a hue range with low > high wraps around red.
dough_detector:
  ros__parameters:
    base_frame: wam_base             # frame of /dough/pose; /camera/pose must be given in it
    dough_thickness: 0.02            # m: the rays meet the dough's top surface, z = this
    # tracking
    image_timeout: 1.0               # s (wall clock) without an image -> "lost: no camera image ..."
    lost_frames: 3                   # frames without a confident detection before "lost: <reason>"
    confirm_frames: 2                # consistent detections before a new or moved dough is published
    smoothing_time_constant: 0.15    # s; 0.0 = no smoothing
    jump_distance: 0.03              # m: a larger change restarts the filter (the dough moved)
    jump_angle_deg: 10.0             # same for the direction of the minor axis
    # colours
    dough_hsv_low: [8, 45, 60]       # beige RGB (235, 200, 140) is HSV (19, 103, 235)
    dough_hsv_high: [32, 175, 255]   # the pin RGB (150, 60, 40) is (5, 187, 150): excluded
    background_hsv_low: [90, 50, 20] # slate worktop RGB (60, 80, 100) is (105, 102, 100)
    background_hsv_high: [130, 255, 235]
    blur_kernel: 5                   # px, odd, 1 = off: Gaussian blur against pixel noise
    median_kernel: 5                 # px, odd, 1 = off: median filter of the dough mask
    # occlusion (pin, arm): outline points next to non-dough, non-worktop patches are hidden
    occlusion_handling: true
    occluder_min_width: 7            # px: thinner patches are ignored (edges, the dough's side wall)
    occluder_margin: 3               # px
    min_visible_fraction: 0.5        # of the perimeter
    min_quarter_fraction: 0.05       # of each quarter of the perimeter (between the axes)
    # confidence checks
    min_blob_pixels: 150             # px: smaller dough-coloured specks are ignored
    fragment_ratio: 0.1              # blobs >= this x the largest are analysed together (one ellipse, or rejected)
    border_margin: 2                 # px: a blob this close to the border is partly out of view
    min_area: 0.003                  # m^2
    max_area: 0.25                   # m^2
    min_axis_ratio: 1.08             # major / minor; rounder: no reliable rolling direction
    max_axis_ratio: 4.0
    max_fit_residual: 0.003          # m, RMS distance of the outline to the ellipse
    wall_correction: true            # map the visible side wall (bottom rim) onto the top rim
