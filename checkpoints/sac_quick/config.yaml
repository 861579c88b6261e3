algo: sac
seed: 0
command: stabletracker train --algo sac --preset quick --out runs/sac_bank --seed
  0 --threads 1 --quiet
task:
  num_scenes: 32
  agents_per_scene: 8
  distance_m: 3.0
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
    distance: 0.02
    velocity: 0.002
    body_rate: 0.004
    action_change: 0.001
    tilt: 0.0
    tilt_free_deg: 60.0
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
total_steps: 6000000
hidden:
- 512
- 512
- 512
learning_rate: 0.0003
buffer_size: 1000000
learning_starts: 25600
batch_size: 512
tau: 0.005
gamma: 0.99
train_freq: 1
gradient_steps: 1
ent_coef_init: 0.01
target_entropy: -4.0
hover_init: true
normalize_reward: false
log_every_steps: 25600
test_every_steps: 500000
test_steps: 300
checkpoint_every_steps: 1000000
