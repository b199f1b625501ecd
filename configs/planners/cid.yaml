# CID planner (IS-DESPOT on the CID POMDP), the settings the evaluation uses.
# Also read by cid-despot (use_importance forced off), pessimistic, optimistic and
# max-likelihood unless they have a file of their own. Keys = cidjax.cid.CIDConfig fields.
# Style-indexed lists: [NORMAL, LONGITUDINALLY_ERRATIC, LATERALLY_ERRATIC, BOTH_ERRATIC].

# search (DESPOT names). The authors used K=500, depth 20, 0.25 s/move in C++; here
# K=100 scenarios and depth 20 (5 s horizon) are the issue's minimum, and the trial
# budget is what fits 0.25 s per decision on a 2-core CPU (see docs/cid.md).
num_scenarios: 100
depth: 20
discount: 0.95
pruning: 0.1            # lambda
gap_xi: 0.95            # xi
num_trials: 4
max_nodes: 512
use_importance: true
max_exo_vehicles: 6     # the model holds the ego + the 6 nearest vehicles
rollout_steps: 3        # default-policy rollout; leaf_value covers the rest of the horizon
leaf_tail_steps: 40     # ... and 10 s past it (a route tail: passes pay off after 5 s)
leaf_conflict_steps: 8  # a leaf checks the lane change under way for 2 s (docs/cid.md)
lane_change_margin: 2.0 # a lane change must beat LANE_KEEP's lower bound by this (no weaving)
lane_change_rear_gap: 2.0  # m: no lane change with a car beside or this close behind in the target lane
lane_change_front_decel: 4.0  # m/s^2: no lane change that needs harder braking behind the target lane's car ahead
lane_change_rear_decel: 4.0   # m/s^2: no lane change that makes the target lane's car behind brake harder (MOBIL)

# observation key for DESPOT branching
obs_position_resolution: 2.0   # m
obs_speed_resolution: 1.0      # m/s

# style-enhanced TTC predictor (eq. 3-5)
a_max: 3.0                 # m/s^2
longitudinal_time: 2.0     # s, t1 of the quartic / eq. 4
lane_change_time: 3.0      # s for one lane width
min_lateral_time: 1.0      # s
exo_d_safe: [10.0, 4.0, 7.0, 4.0]     # m: erratic drivers keep less room
sigma_lon: [0.05, 0.6, 0.05, 0.6]     # m per 0.25 s step
sigma_lat: [0.02, 0.02, 0.3, 0.3]     # m per 0.25 s step

# ego speed rule, mirroring the world's ego controller (configs/world/default.yaml, ego:)
ego_a_max: 2.0             # m/s^2, eq. 3
ego_longitudinal_time: 0.5 # s, t1 of the ego's quartic
ego_max_accel: 3.0         # m/s^2
ego_max_decel: 8.0         # m/s^2
# d_safe = ego_d_safe + 8 P(lon erratic) + 4 P(lat erratic) of its leader
ego_d_safe: 8.0
ego_d_safe_lon_erratic: 8.0
ego_d_safe_lat_erratic: 4.0
lateral_threat_probability: 0.5

# reward, paper IV-B-5
lane_weight: 100.0
speed_weight: 20.0
collision_weight: 1000.0
collision_distance: 4.0
collision_margin: 0.5   # m on every side of the ego's box in the planner's collision test:
                        # room for the model's error (normal episode 76, docs/cid.md)
# route-aware lane term (docs/cid.md, "Route-aware lane term"): full weight within 150 m of
# the goal, 5 % farther away; route_lane_factor: 1.0 is the paper's reward read literally
route_lane_distance: 150.0   # m before the goal (the world's mandatory_distance)
route_lane_factor: 0.05

# importance proposal q (paper IV-C)
proposal_range: 25.0    # m
proposal_shift: 0.5     # sigma
style_mix: 0.3
