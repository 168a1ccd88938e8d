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
    num_threads: 0                 # CPU threads of the inference runtime (onnxruntime or torch); 0: its default
    position_variance: 0.25        # m^2, diagonal of pose_with_covariance (x, y, z)
    orientation_variance: 0.03     # rad^2, diagonal of pose_with_covariance (roll, pitch, yaw)
    diagnostics_period: 1.0        # seconds between /diagnostics messages
    camera_mounting: []            # camera pose in the robot base [x, y, z, qx, qy, qz, qw]; [] publishes the camera pose
    base_frame: ""                 # the robot frame that camera_mounting refers to (default base_link when it is set)
