rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 20937008710
  starting_time:
    nanoseconds_since_epoch: 1798209379535118627
  message_count: 1201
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
      type_description_hash: RIHS01_617a64bd9028239cff82f1bb73fe1e34fb4cbd76224ac902f02bbe2172e3d5d4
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
      type_description_hash: RIHS01_116ac2223fb051d3b811be3401de715489b62fbfec0ba7a2cc782aaa5c29f4c2
    message_count: 400
  - topic_metadata:
      name: /nidm/world
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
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
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
    message_count: 1
  - topic_metadata:
      name: /nidm/predictions
      type: nidm_msgs/msg/PredictionArray
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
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
      type_description_hash: RIHS01_61ebe59e2baa0db94fe7b5b18bd79e6e5b2f26685f5428ec7dd0e37bd014b8a3
    message_count: 400
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - sample_sumo_0.mcap
  files:
  - path: sample_sumo_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1798209379535118627
    duration:
      nanoseconds: 20937008710
    message_count: 1201
  custom_data:
    recorded_by: nidm_ros evaluator
    world: sumo
    world_description: '{"world": "sumo", "sumo_version": "1.28.0", "sumo_config": {"car_following_model": "EIDM", "reaction_time": 0.5, "look_ahead_time": 4.0, "driving_error_persistence": 3.0, "estimation_error_persistence": 10.0, "coolness": 0.99, "leader_speed_error": 0.02, "gap_error": 0.1, "driving_error": 0.04, "max_jerk": 3.0, "acceleration_exponent": 4.0, "dawdling": 0.5, "emergency_decel": 9.0, "vehicle_max_speed": 50.0, "lane_change_model": "LC2013", "assertiveness": {"aggressive": 2.0, "timid": 1.0}, "ballistic": true}, "sumo_network": "/root/.cache/nidm_ros/sumo/ramp-0af8e3e45d30c048.net.xml", "road": {"main_length": 500.0, "ramp_start": 200.0, "ramp_end": 300.0, "lane_width": 3.75, "dt": 0.1}}'
  ros_distro: jazzy
