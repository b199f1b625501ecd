# SimMobilityST baseline (paper V-A-2): SimMobility short-term's MITSIM driver as the ego.
# Keys = cidjax.baselines.SimMobilityConfig fields (all required). Units m, s, m/s, m/s^2.
desired_speed_factor: 1.0     # x road speed limit
# MITSIM acceleration limits (SimMobility's car tables at urban speeds, converted from ft/s^2)
max_accel: 2.4
normal_decel: 2.0
max_decel: 4.4
# headway regimes (SimMobility's hBufferUpper / hBufferLower)
headway_upper_s: 1.6
headway_lower_s: 0.8
# car-following regime a = alpha v^beta / g^gamma |dv|^lambda (Ahmed's estimates as
# SimMobility uses them, traffic-density term = 1): [alpha, beta, gamma, lambda]
cf_accel: [0.0400, 0.7220, 0.2420, 0.6820]
cf_decel: [-0.0418, 0.0000, 0.1510, 0.6840]
min_response_distance_m: 5.0
# discretionary lane change trigger (SimMobility: satisfied distance 20 m)
satisfied_gap_m: 20.0
speed_indifference: 1.0
# critical gaps, ln G = beta0 + beta_dv dv + beta_dv_neg min(0,dv) + beta_dv_pos max(0,dv)
# + sigma eps (Ahmed 1996, as in MITSIM / SimMobility): [beta0, beta_dv, beta_dv_neg,
# beta_dv_pos, sigma]; dv = other speed - ego speed
dlc_lead: [0.508, 0.0, -0.420, 0.0, 0.488]
dlc_lag: [2.020, 0.0, 0.153, 0.188, 0.526]
mlc_lead: [0.384, 0.0, 0.0, 0.0, 0.859]
mlc_lag: [0.587, 0.0, 0.048, 0.356, 1.073]
min_critical_gap_m: 1.0
gap_noise_scale: 1.0          # 1 = MITSIM's random critical gaps; 0 = median gaps
mandatory_distance_m: 200.0   # mandatory change this far before the goal / a lane drop
wait_margin_m: 5.0            # no gap: brake to stop this far before that point
min_lane_room_m: 50.0
lane_margin_m: 0.3
lateral_lookahead_s: 0.0      # MITSIM: a car counts in the lanes it overlaps now
min_time_between_changes_s: 4.0
command_horizon_s: 2.0        # s a speed change is commanded over (target = v + a * this)
