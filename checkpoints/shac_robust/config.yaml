seed: 2
command: 'stabletracker train --preset robust --seed 2 --out runs/sweep_gru/s2 actor_memory_dim=32
  privileged_critic=True [in: stabletracker sweep --preset robust --seeds 1-7,9 --jobs
  2 --threads 1 actor_memory_dim=32 privileged_critic=true --out runs/sweep_gru]'
airframe_record:
  name: visfly
  parameters:
    mass_kg: 0.46
    inertia_kgm2:
    - 0.00101
    - 0.00153
    - 0.00203
    arm_length_m: 0.075
    yaw_torque_coeff_m: 0.016
    max_thrust_per_rotor_n: 5.0
    motor_time_constant_s: 0.033
    drag_lin_nspm:
    - 0.005
    - 0.005
    - 0.00575
    drag_quad_ns2pm2:
    - 0.0031
    - 0.0031
    - 0.0092
    ctbr_max_acc_g: 3.0
    ctbr_max_rate_radps:
    - 3.0
    - 3.0
    - 3.0
    rate_kp_per_s:
    - 60.0
    - 50.0
    - 55.0
    rate_kd_s:
    - 0.001
    - 0.001
    - 0.001
  sha256: 0b8eff917b4939333d7fb4e1dbda53c2e755a837d7bf829eb574f2a37389b189
task:
  num_scenes: 128
  agents_per_scene: 8
  distance_m: 3.0
  distance_range_m:
  - 1.0
  - 6.0
  distance_changes_per_s: 0.1
  obs_distance: true
  obs_attitude: heading
  episode_steps: 1000
  start_distance_min_m: 1.0
  start_distance_max_m: 5.0
  start_height_offset_min_m: -0.5
  start_height_offset_max_m: 1.0
  min_start_height_m: 0.3
  start_tilt_max_deg: 90.0
  obs_noise_pos_m: 0.02
  obs_noise_vel_mps: 0.05
  drag_scale_min: 0.5
  drag_scale_max: 1.5
  max_distance_m: 12.0
  min_height_m: 0.0
  redraw_every_steps: 1000
  airframe: visfly
  sim:
    ctrl_dt_s: 0.03
    physics_dt_s: 0.005
    gravity_mps2: 9.81
    command_delay_steps: 0
    saturation: hard
  reward:
    alive: 0.1
    perception: 0.25
    distance: 0.15
    velocity: 0.002
    body_rate: 0.004
    action_change: 0.001
    tilt: 0.0
    tilt_free_deg: 60.0
    image: 0.45
    image_smooth_rad: 0.005
    image_slow_vertical: 0.0
    image_slow_speed_mps: 1.5
    image_fast_speed_mps: 2.5
    relative_velocity: 0.02
    relative_velocity_slow: 0.0
    ground: 1.0
    ground_margin_m: 0.5
    ground_lookahead_s: 0.5
  camera:
    width_px: 640
    height_px: 480
    hfov_deg: 90.0
    mount_pitch_deg: 0.0
  paths:
    n_points_min: 4
    n_points_max: 6
    radius_min_m: 1.5
    radius_max_m: 6.0
    corner_fraction: 0.0
    corner_radius_min_m: 0.5
    corner_radius_max_m: 2.5
    stretch_max: 1.0
    mirror_fraction: 0.5
    angle_jitter: 0.35
    speed_min_mps: 0.5
    speed_max_mps: 5.0
    speed_floor_mps: 0.2
    altitude_min_m: 1.0
    altitude_max_m: 2.0
    min_turn_radius_m: 0.4
    holdout_min_distance: 0.15
    dt_s: 0.01
    max_tries: 100
  perception:
    sensor:
      kind: realistic
      latency_steps: 2
      pixel_noise_px: 2.0
      range_noise_frac: 0.05
      max_range_m: 10.0
      edge_margin_px: 8.0
      dropout_prob: 0.05
      burst_start_prob: 0.005
      burst_steps: 10
    estimator:
      accel_noise_mps2: 2.0
      init_pos_std_m: 0.1
      init_vel_std_mps: 0.2
      own_pos_noise_m: 0.02
      own_vel_noise_mps: 0.05
      own_att_noise_deg: 0.5
      own_gyro_noise_radps: 0.02
      coast_limit_s: 0.5
  perception_fraction: 0.3
  randomisation:
    command_delay_steps:
    - 0
    - 3
    motor_time_constant_s:
    - 0.02
    - 0.06
    thrust_scale:
    - 0.8
    - 1.2
    mass_scale:
    - 0.85
    - 1.2
    inertia_scale:
    - 0.7
    - 1.3
    wind_mps:
    - 0.0
    - 3.0
    gust_mps:
    - 0.0
    - 1.5
    sensor_latency_steps:
    - 0
    - 3
    pixel_noise_px:
    - 1.0
    - 4.0
    range_noise_frac:
    - 0.02
    - 0.1
    dropout_prob:
    - 0.0
    - 0.15
    harsh_fraction: 0.0
  obs_history_steps: 0
  obs_history_detached: false
  agile_fraction: 0.25
  agile:
    speed_max_mps: 5.0
    speed_min_mps: 0.5
    acc_max_mps2:
    - 5.0
    - 10.0
    jerk_max_mps3: 40.0
    response_s: 0.25
    segment_s:
    - 0.7
    - 3.0
    stop_prob: 0.2
    reverse_prob: 0.2
    max_turn_deg: 150.0
    climb_max_mps: 1.0
    height_m:
    - 1.0
    - 4.0
    half_duration_s: 20.0
    dt_s: 0.01
total_steps: 6000000
horizon: 32
gamma: 0.99
td_lambda: 0.95
actor_hidden:
- 256
- 256
actor_memory_dim: 32
critic_hidden:
- 256
- 256
layer_norm: true
init_std: 0.2
final_std: 0.05
actor_lr: 0.001
critic_lr: 0.001
lr_final_fraction: 0.2
weight_decay: 0.0001
betas:
- 0.7
- 0.95
actor_grad_clip: 1.0
critic_grad_clip: 1.0
critic_iterations: 2
critic_minibatches: 4
target_polyak: 0.2
use_critic: true
privileged_critic: true
gradient_decay: 1.0
max_bad_updates: 20
grad_spike_factor: 0.0
spike_max_skips: 10
test_every_steps: 1000000
test_steps: 300
checkpoint_every_steps: 1000000
compile_dynamics: true
trim: true
trim_range: true
