# Default simulated dVRK scenario: MTMR at a console, PSM1 through a trocar above a silicone
# phantom, and a short scripted task (approach, a 2 cm stroke in contact, lift).
# Units: SI ([m], [rad], [s], [N], [kg]); frames: world z up, each arm's base frame as in
# hal/models. Field meanings and valid ranges: hal/mujoco/scenario.py and plan.py.
#
# Surgeon plan coordinates: MTM handle targets in the MTM base frame. The handle starts at
# (0, -0.4434, -0.0762) (fk of mtm.q0). Under the default teleoperation (scale 0.2, the
# registration R_sm = SimWorld.rotation_psm_base_from_mtm_base(), anchored at t = 0) a
# handle motion of 5 cm moves the tool 1 cm in the same world direction. The tool tip starts
# 2 cm above the phantom (tool frame at z = 0.12 m, tip sphere 2 mm): it touches at a handle
# motion of -0.09 m in z; -0.105 m presses ~0.9 N.
name: default
description: short demo task — approach, one stroke in contact, lift
seed: 1
dt_s: 0.001
duration_s: 12.0

mtm:
  name: MTMR
  base: {position_m: [0.0, 0.8, 1.0], rpy_rad: [0.0, 0.0, 0.0]}
  # Shoulder and elbow mid-range; wrist pitch such that the handle's orientation equals the
  # PSM tool's (in the world), so teleoperation is aligned from the start.
  q0: [0.0, 0.35, -0.25, 0.0, 1.4708, 0.0, 0.0]
  # servo_jp PID (an enabled MTM holds its position with it until efforts are commanded):
  # ω = 60 rad/s, critically damped on the joint inertia at q0, ki = kp ω / 10.
  pid:
    kp: [240.0, 340.0, 150.0, 1.1, 0.54, 0.31, 0.054]
    ki: [1400.0, 2000.0, 900.0, 6.5, 3.2, 1.9, 0.32]
    kd: [7.9, 11.4, 5.0, 0.036, 0.018, 0.0104, 0.0018]
    i_limit: [1.49, 2.57, 1.57, 0.25, 0.077, 0.077, 0.018]

psm:
  name: PSM1
  # Base origin = remote centre of motion = the trocar, 10 cm above the phantom surface;
  # tilted 0.35 rad about x (pitch q0 = 0.35 brings the shaft back to vertical).
  base: {position_m: [0.0, 0.0, 0.2], rpy_rad: [0.35, 0.0, 0.0]}
  q0: [0.0, 0.35, 0.0865, 0.0, 0.0, 0.0]
  # servo_jp PID: ω = 90 rad/s (14 Hz), critically damped on the joint inertia at q0,
  # ki = kp ω / 10 (removes the insertion's ~4 N gravity load), |ki ∫e| ≤ 0.8 ftmax.
  pid:
    kp: [650.0, 630.0, 4900.0, 1.6, 0.8, 0.8]
    ki: [5800.0, 5700.0, 44000.0, 14.5, 7.3, 7.3]
    kd: [14.4, 14.0, 108.0, 0.036, 0.018, 0.018]
    i_limit: [2.6, 2.6, 7.9, 0.26, 0.2, 0.16]
  tool_tip_radius_m: 0.002

phantom:
  pose: {position_m: [0.0, 0.0, 0.10], rpy_rad: [0.0, 0.0, 0.0]}
  size_m: [0.15, 0.15, 0.02]
  support_thickness_m: 0.03
  stiffness_n_per_m: 300.0   # 1 N indents 3.3 mm
  damping_n_s_per_m: 5.0     # critically damped with the 20 g surface
  surface_mass_kg: 0.02
  friction: 0.3
  contact_timeconst_s: 0.005

# Organ motion: slow breathing-like heave of 1 mm at 0.25 Hz.
phantom_motion:
  - {kind: sine, amplitude_m: [0.0, 0.0, 0.001], frequency_hz: 0.25}

sensor:
  noise_sigma_n: 0.02
  bias_n: [0.05, -0.03, 0.08]
  bandwidth_hz: 200.0

surgeon:
  stiffness_n_per_m: 300.0
  damping_n_s_per_m: 10.0
  max_force_n: 20.0
  tremor: {frequency_min_hz: 8.0, frequency_max_hz: 12.0, amplitude_m: 0.0001}
  wander: {amplitude_m: 0.002, frequency_hz: 0.15}
  interpolation: min_jerk
  operator_present_at_start: true
  grasp_at_start: true
  plan:
    - {t_s: 0.0, position_m: [0.0, -0.4434, -0.0762]}
    - {t_s: 1.0, position_m: [0.0, -0.4434, -0.0762]}
    - {t_s: 3.5, position_m: [-0.05, -0.4434, -0.1812]}
    - {t_s: 7.0, position_m: [0.05, -0.4434, -0.1812]}
    - {t_s: 9.0, position_m: [0.05, -0.4434, -0.1262]}
    - {t_s: 11.0, position_m: [0.0, -0.4434, -0.0762]}
