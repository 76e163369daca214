rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 3996903002
  starting_time:
    nanoseconds_since_epoch: 1797202077750408664
  message_count: 1200
  topics_with_message_count:
  - topic_metadata:
      name: /nidm/scene
      type: nidm_msgs/msg/TrafficScene
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_f291e379428096e80b4398617c66ad8bd7af8b4082f7679e991e452088c542d5
    message_count: 400
  - topic_metadata:
      name: /nidm/ground_truth
      type: nidm_msgs/msg/GroundTruth
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 0
          nsec: 0
        lifespan:
          sec: 0
          nsec: 0
        liveliness: system_default
        liveliness_lease_duration:
          sec: 0
          nsec: 0
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a52377298f426a401e6c57120c541adbd13eb7fe748d44be0c8670000148aa03
    message_count: 400
  - topic_metadata:
      name: /nidm/predictions
      type: nidm_msgs/msg/PredictionArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: unknown
        depth: 0
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_ddc4eea7c019c2015c6a88a5c7b04f6c05facf630718b3e398040860b21f8fcb
    message_count: 400
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - sample_0.mcap
  files:
  - path: sample_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1797202077750408664
    duration:
      nanoseconds: 3996903002
    message_count: 1200
  custom_data:
    recorded_by: nidm_ros evaluator
  ros_distro: jazzy
