# Parameters of the eposenet localizer node, with their defaults.
# Use: ros2 run eposenet_ros localizer --ros-args --params-file config/localizer.yaml
/**:
  ros__parameters:
    model_path: ""                 # required: model.onnx from eposenet-export, or a training checkpoint
    allow_torchscript: false       # TorchScript files are code: load them only when this is true
    device: cpu                    # cpu | cuda | cuda:K | auto
    frame_id: map                  # header.frame_id of the published poses
    image_qos: sensor_data         # sensor_data (best effort; matches any publisher) | reliable
    max_image_pixels: 16777216     # larger frames are rejected (4096 x 4096)
    num_threads: 0                 # CPU threads of onnxruntime or torch, and of faiss past 10k frames; 0: default
    refine_pose: true              # the retrieval-refined pose when the model file carries retrieval data
    geometric_refinement: true     # with model.map.npz beside the model (eposenet-export --map): the PnP pose
    geometric_candidates: 5        # map keyframes a frame is matched against
    geometric_lookup_candidates: 5 # and those its plain 16x12 thumbnail finds (0: none)
    geometric_min_inliers: 30      # fewest PnP inliers a geometric pose is published with
    geometric_reprojection_px: 8.0 # RANSAC threshold at 640 px wide, scaled with the width
    position_variance: 0.25        # m^2, diagonal of pose_with_covariance (x, y, z), for models without --uncertainty
    orientation_variance: 0.03     # rad^2, the same for roll, pitch, yaw
    covariance: variance           # with --uncertainty: variance-matched (EKFs) or quantile (95% ellipses)
    rejection_level: 0.95          # level of the stated pose0_rejection_threshold (0.9, 0.95 or 0.99)
    diagnostics_period: 1.0        # seconds between /diagnostics messages
    camera_mounting: []            # camera pose in the robot base [x, y, z, qx, qy, qz, qw]; [] publishes the camera pose
    base_frame: ""                 # the robot frame that camera_mounting refers to (default base_link when it is set)
    mounting_from_tf: false        # take the mounting from TF (base_frame -> the image's frame_id); needs tf2_ros
    initialpose_topic: ""          # e.g. /initialpose: publish one seed once a frame is confident enough ("" off)
    initialpose_max_position_sigma: 0.5      # m; needs a model trained with --uncertainty
    initialpose_max_orientation_sigma: 0.2   # rad
    gate_max_position_sigma: 0.0             # m; frames above it are lost: pose_with_covariance only (0: off)
    gate_max_orientation_sigma: 0.0          # rad; the same for orientation (0: off)
    gate_dimensions: pose                    # what the limits test: pose (any direction) or planar (x-y, yaw)
    relocalize_timeout: 10.0                 # s the relocalize service waits for a seed before it answers failure
    localized_window: 10                     # frames the localized state is decided on
    localized_threshold: 7                   # localized once 7 of the last 10 pass the gate, lost once 7 fail it
    localized_timeout: 2.0                   # s without a frame after which the node is not localized (0: never)
    publish_tf: false                        # broadcast map -> odom on /tf (REP-105); never beside AMCL
    odom_frame: odom                         # odometry's frame, the child of the broadcast
    transform_tolerance: 0.1                 # s the broadcast is stamped ahead; most odom -> base may lie off
    tf_publish_rate: 10.0                    # Hz the held map -> odom is re-stamped between fixes
    tf_smoothing: 0.0                        # share of the held map -> odom kept at each fix (0: replaced)
