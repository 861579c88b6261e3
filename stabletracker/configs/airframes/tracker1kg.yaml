# A 1 kg class tracking quadrotor like the one Elastic Tracker flew (0.98 kg; docs/sources.md, Elastic Tracker).
# Inertia and drag scaled from the VisFly frame by mass and arm length (our estimate, not measured).
name: tracker1kg
mass_kg: 0.98
inertia_kgm2: [4.9e-3, 4.9e-3, 8.8e-3]
arm_length_m: 0.125
yaw_torque_coeff_m: 0.016
max_thrust_per_rotor_n: 8.0        # thrust-to-weight about 3.3
motor_time_constant_s: 0.04
drag_lin_nspm: [0.011, 0.011, 0.012]
drag_quad_ns2pm2: [0.0066, 0.0066, 0.0196]
ctbr_max_acc_g: 2.5
ctbr_max_rate_radps: [3.0, 3.0, 3.0]
rate_kp_per_s: [40.0, 40.0, 30.0]
rate_kd_s: [0.001, 0.001, 0.001]
