scene:
  robot: alma
  num_envs: 4096
  terrain:
    num_rows: 10
    num_cols: 20
    cell_size: 8.0
    horizontal_scale: 0.1
    border: 5.0
    proportions:
      flat: 0.1
      rough: 0.2
      obstacles: 0.2
      stairs_up: 0.2
      stairs_down: 0.2
      slope: 0.1
    difficulty_range:
    - 0.0
    - 1.0
    seed: 0
sim:
  timestep: 0.005
  decimation: 4
  nconmax: 32
  njmax: 160
  iterations: 10
  ls_iterations: 20
  cone: null
  impratio: null
  max_speed: 1000.0
  max_base_speed: 20.0
  backend: warp
  threads: 0
  cuda_graph: true
  graph_env_step: true
episode_length_s: 12.0
seed: 42
device: ''
log_interval: 24
actions:
  joint_pos:
    joint_names: []
    scale: 0.5
    use_default_offset: true
    clip:
    - -100.0
    - 100.0
observations:
  policy:
    terms:
      projected_gravity:
        func: wbpose.envs.mdp.observations:projected_gravity
        params: {}
        noise: 0.05
        scale: 1.0
        clip: null
        frame: base
        units: 1 (unit vector)
      base_lin_vel:
        func: wbpose.envs.mdp.observations:base_lin_vel
        params: {}
        noise: 0.1
        scale: 1.0
        clip: null
        frame: base
        units: m/s
      base_ang_vel:
        func: wbpose.envs.mdp.observations:base_ang_vel
        params: {}
        noise: 0.2
        scale: 1.0
        clip: null
        frame: base
        units: rad/s
      joint_pos:
        func: wbpose.envs.mdp.observations:joint_pos_rel
        params: {}
        noise: 0.01
        scale: 1.0
        clip: null
        frame: joint, relative to q_def
        units: rad
      last_action:
        func: wbpose.envs.mdp.observations:last_action
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: action
        units: 1 (raw policy output)
      keypoint_error:
        func: wbpose.tasks.pose_tracking.mdp.observations:keypoint_error
        params:
          command: ee_pose
        noise: 0.0
        scale: 1.0
        clip: null
        frame: base
        units: m (3 keypoints x xyz, target minus current)
    enable_noise: true
  critic:
    terms:
      projected_gravity:
        func: wbpose.envs.mdp.observations:projected_gravity
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: base
        units: 1 (unit vector)
      base_lin_vel:
        func: wbpose.envs.mdp.observations:base_lin_vel
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: base
        units: m/s
      base_ang_vel:
        func: wbpose.envs.mdp.observations:base_ang_vel
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: base
        units: rad/s
      joint_pos:
        func: wbpose.envs.mdp.observations:joint_pos_rel
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: joint, relative to q_def
        units: rad
      last_action:
        func: wbpose.envs.mdp.observations:last_action
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: action
        units: 1 (raw policy output)
      keypoint_error:
        func: wbpose.tasks.pose_tracking.mdp.observations:keypoint_error
        params:
          command: ee_pose
        noise: 0.0
        scale: 1.0
        clip: null
        frame: base
        units: m (3 keypoints x xyz, target minus current)
      foot_forces:
        func: wbpose.envs.mdp.observations:foot_contact_forces
        params: {}
        noise: 0.0
        scale: 0.01
        clip: null
        frame: world
        units: 10^2 N
      ee_added_mass:
        func: wbpose.envs.mdp.observations:ee_added_mass
        params: {}
        noise: 0.0
        scale: 1.0
        clip: null
        frame: '-'
        units: kg
      command_phase:
        func: wbpose.tasks.pose_tracking.mdp.observations:command_phase
        params:
          command: ee_pose
        noise: 0.0
        scale: 1.0
        clip: null
        frame: '-'
        units: '1'
      keypoint_best_dist:
        func: wbpose.tasks.pose_tracking.mdp.observations:keypoint_best_dist
        params:
          command: ee_pose
        noise: 0.0
        scale: 1.0
        clip: null
        frame: '-'
        units: m
    enable_noise: false
commands:
  ee_pose:
    func: wbpose.tasks.pose_tracking.mdp.commands:KeypointPoseCommand
    params:
      resampling_time_s: 4.0
      reward_window_s: 2.0
      cube_size: 0.3
      body_offset_xy: 0.2
      body_offset_z:
      - -0.3
      - 0.1
      body_offset_rpy: 0.5235987755982988
      min_height: 0.08
      integral_gain: 0.0
      integral_start_s: 1.0
      integral_limit: 0.05
      integral_max_error: 0.05
      replay_probability: 0.0
      replay_min_error: 0.05
      replay_buffer_size: 4096
rewards:
  keypoint_tracking:
    func: wbpose.tasks.pose_tracking.mdp.rewards:keypoint_tracking
    params:
      command: ee_pose
      std: 0.05
    weight: 13.0
    scale_by_dt: true
  keypoint_progress:
    func: wbpose.tasks.pose_tracking.mdp.rewards:keypoint_progress
    params:
      command: ee_pose
    weight: 80.0
    scale_by_dt: true
  feet_contact:
    func: wbpose.envs.mdp.rewards:feet_contact_force
    params:
      threshold: 1.0
      max_force: null
    weight: 0.015
    scale_by_dt: true
  initial_leg_joints:
    func: wbpose.envs.mdp.rewards:initial_leg_joints
    params:
      std: 0.05
    weight: 0.4
    scale_by_dt: true
  joint_torque:
    func: wbpose.envs.mdp.rewards:joint_torque_l2
    params: {}
    weight: -3.0e-05
    scale_by_dt: true
  joint_acc:
    func: wbpose.envs.mdp.rewards:joint_acc_l2
    params: {}
    weight: -3.0e-06
    scale_by_dt: true
  action_rate:
    func: wbpose.envs.mdp.rewards:action_rate_l2
    params: {}
    weight: -0.05
    scale_by_dt: true
  target_limits:
    func: wbpose.envs.mdp.rewards:target_beyond_limits_l1
    params: {}
    weight: -1.3
    scale_by_dt: true
  termination:
    func: wbpose.envs.mdp.rewards:terminated
    params: {}
    weight: 0.0
    scale_by_dt: true
terminations:
  time_out:
    func: wbpose.envs.mdp.terminations:time_out
    params: {}
    time_out: true
  base_contact:
    func: wbpose.envs.mdp.terminations:base_contact
    params:
      threshold: 1.0
    time_out: false
  knee_contact:
    func: wbpose.envs.mdp.terminations:knee_contact
    params:
      threshold: 1.0
    time_out: false
events:
  reset_robot:
    func: wbpose.envs.mdp.events:ResetFromDataset
    params:
      source: settle
      path: ''
      per_cell: 16
      duration_s: 2.0
      max_tilt_deg: 55.0
    mode: reset
    interval_range_s:
    - 0.0
    - 0.0
  arm_start:
    func: wbpose.tasks.pose_tracking.mdp.events:RandomArmStart
    params:
      probability: 0.25
      min_ee_height: 0.0
    mode: reset
    interval_range_s:
    - 0.0
    - 0.0
  ee_mass:
    func: wbpose.envs.mdp.events:RandomizeEEMass
    params:
      mass_range:
      - 0.0
      - 2.0
    mode: startup
    interval_range_s:
    - 0.0
    - 0.0
  ee_impulse:
    func: wbpose.envs.mdp.events:EEImpulse
    params:
      force: 10.0
    mode: interval
    interval_range_s:
    - 3.0
    - 4.0
  push_base:
    func: wbpose.envs.mdp.events:push_base
    params:
      velocity: 0.5
    mode: interval
    interval_range_s:
    - 6.0
    - 10.0
curriculum:
  tracking_std:
    func: wbpose.tasks.pose_tracking.mdp.curriculum:TrackingStd
    params:
      reward: keypoint_tracking
      command: ee_pose
      start: 0.25
      final: 0.05
      ratio: 0.5
      rate: 0.05
  terrain_levels:
    func: wbpose.tasks.pose_tracking.mdp.curriculum:TerrainLevels
    params:
      command: ee_pose
      up_position_m: 0.2
      up_orientation_deg: 20.0
      down_position_m: 0.8
      down_orientation_deg: 120.0
      max_init_level: 4
