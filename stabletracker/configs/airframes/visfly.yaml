# VisFly default quadrotor ("drone_state"), the paper's simulator (docs/sources.md, VisFly).
name: visfly
mass_kg: 0.46
inertia_kgm2: [1.01e-3, 1.53e-3, 2.03e-3]
arm_length_m: 0.075
yaw_torque_coeff_m: 0.016
max_thrust_per_rotor_n: 5.0        # thrust-to-weight about 4.4
motor_time_constant_s: 0.033
drag_lin_nspm: [0.005, 0.005, 0.00575]
drag_quad_ns2pm2: [0.0031, 0.0031, 0.0092]
ctbr_max_acc_g: 3.0
ctbr_max_rate_radps: [3.0, 3.0, 3.0]
rate_kp_per_s: [60.0, 50.0, 55.0]
rate_kd_s: [0.001, 0.001, 0.001]
