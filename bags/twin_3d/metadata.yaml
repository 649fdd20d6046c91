rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 258768000000000
  files:
  - duration:
      nanoseconds: 258768000000000
    message_count: 600
    path: twin_3d.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
  message_count: 600
  relative_file_paths:
  - twin_3d.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 600
    topic_metadata:
      name: /plant/frame
      offered_qos_profiles: []
      serialization_format: cdr
      type: boiler_ctrl_msgs/msg/PlantFrame
      type_description_hash: 
        RIHS01_4ae2b65eda25b505874f633a907dc6ec66ed47fc11e22a6ab46509e90f1efc57
  version: 9
