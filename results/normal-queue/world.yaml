max_vehicles: 12
step_s: 0.25
substeps: 5
time_limit_s: 200.0
exit_margin: 10.0
ego:
  length: 4.5
  width: 1.8
  a_max: 2.0
  d_safe: 8.0
  v_max_factor: 1.0
  lon_horizon_s: 0.5
  lc_duration_s: 3.0
  lat_min_horizon_s: 1.0
  max_accel: 3.0
  max_decel: 8.0
normal:
  desired_speed_factor:
  - 0.85
  - 1.05
  time_headway:
  - 1.2
  - 1.8
  min_gap:
  - 2.0
  - 3.0
  max_accel:
  - 1.0
  - 2.0
  comfort_decel:
  - 1.5
  - 2.5
  politeness:
  - 0.1
  - 0.5
  lc_threshold:
  - 0.15
  - 0.35
  safe_decel:
  - 2.0
  - 3.0
  lc_duration:
  - 3.0
  - 5.0
  lat_omega:
  - 1.5
  - 2.5
  lc_cooldown_s: 6.0
  idm_delta: 4.0
  max_lat_accel: 2.0
  max_decel: 8.0
  mandatory_distance: 150.0
  path_margin: 0.3
  accel_noise_std:
  - 0.0
  - 0.0
  accel_noise_tau: 1.0
  lane_bias_scale: 0.0
  wander_std:
  - 0.0
  - 0.0
  wander_tau: 1.0
  max_lane_offset: 0.0
  shy_clearance: 0.0
  shy_distance: 0.0
  hesitation_prob: 0.0
  hesitation_s:
  - 0.0
  - 0.0
  hesitation_at:
  - 0.0
  - 0.0
lon_erratic:
  event_rate:
  - 0.4
  - 0.9
  brake:
  - 3.5
  - 7.0
  boost:
  - 2.0
  - 3.5
  speed_lo:
  - 0.2
  - 0.5
  speed_hi:
  - 1.6
  - 2.2
  p_brake: 0.4
  p_boost: 0.3
  speed_gain: 1.5
  min_gap: 1.0
  time_headway: 0.6
lat_erratic:
  osc_amplitude:
  - 0.4
  - 0.8
  osc_frequency:
  - 0.2
  - 0.5
  event_rate:
  - 0.1
  - 0.25
  abort_prob:
  - 0.3
  - 0.6
  lc_duration:
  - 1.2
  - 2.2
  lat_omega:
  - 3.0
  - 4.5
  abort_fraction:
  - 0.3
  - 0.7
  max_lat_accel: 4.0
