# The shifted test world of the human-trained classifiers (docs/inference.md, issue 23):
# configs/world/human.yaml with twice the normal drivers' in-lane wander (wander_std) and
# offset (lane_bias_scale); every other key is human.yaml's (max_lane_offset still caps
# bias + wander at 1 m). Not for training: a test set outside the training ranges.
# The world's static configuration (cidjax.world.config.WorldConfig). Every key is required.
# Ranges [lo, hi] are sampled uniformly per vehicle at reset. Units: m, s, m/s, m/s^2, Hz.
max_vehicles: 12        # V slots per episode, index 0 = ego; shared by every scenario
step_s: 0.25            # the paper's decision period
substeps: 5             # integration sub-steps per step; collisions checked at each
time_limit_s: 200.0     # the paper's slowest planner averages 162 s
exit_margin: 10.0       # an exo-vehicle this far past the road end leaves the episode

ego:
  length: 4.5
  width: 1.8
  a_max: 2.0            # a_max of eq. 3
  d_safe: 8.0           # default d_safe of eq. 3 (bumper to bumper)
  v_max_factor: 1.0     # eq. 3 v_max = factor * road speed limit
  lon_horizon_s: 0.5    # t1 of the longitudinal quartic, re-planned every sub-step (see docs)
  lc_duration_s: 3.0    # duration of the lateral quintic of a lane change
  lat_min_horizon_s: 1.0
  max_accel: 3.0        # actuator limits on the commanded acceleration
  max_decel: 8.0

normal:                 # IDM (Treiber et al. 2000) + MOBIL (Kesting et al. 2007), human variability
  desired_speed_factor: [0.8, 1.2]     # x road speed limit (used when a scenario gives none)
  time_headway: [1.0, 1.8]             # IDM T, s (NGSIM calibrations, docs/world.md)
  min_gap: [1.0, 3.0]                  # IDM s0, m
  max_accel: [0.6, 2.0]                # IDM a, m/s^2
  comfort_decel: [1.0, 3.0]            # IDM b, m/s^2
  politeness: [0.0, 0.6]
  lc_threshold: [0.1, 0.4]
  safe_decel: [2.0, 4.0]
  lc_duration: [3.0, 6.0]              # lateral profile of a lane change (plus any hesitation)
  lat_omega: [1.5, 2.5]                # lateral tracking natural frequency, rad/s
  lc_cooldown_s: 6.0                   # minimum time between discretionary changes
  idm_delta: 4.0
  max_lat_accel: 2.0
  max_decel: 8.0                       # physical braking limit
  mandatory_distance: 150.0            # start merging this far before a lane drop
  path_margin: 0.3                     # lateral clearance under which a car is "in my path"
  # Human variability (cidjax/world/drivers/human.py), on for every exo-vehicle.
  accel_noise_std: [0.15, 0.45]        # m/s^2, OU acceleration noise per driver
  accel_noise_tau: 1.5                 # s, its correlation time
  lane_bias_scale: 0.5                 # m, Laplace scale of a driver's offset from the centre
  wander_std: [0.2, 0.6]               # m, OU in-lane wander per driver
  wander_tau: 6.0                      # s
  max_lane_offset: 1.0                 # m, cap on bias + wander
  shy_clearance: 0.4                   # m kept from a vehicle beside
  shy_distance: 5.0                    # m: "beside" = centres closer than half the lengths + this
  hesitation_prob: 0.15                # probability that a MOBIL lane change pauses
  hesitation_s: [0.5, 2.0]             # s, length of the pause
  hesitation_at: [0.2, 0.45]           # fraction of the profile where it pauses

lon_erratic:            # stays in lane; random hard braking / acceleration / speed jumps
  event_rate: [0.4, 0.9]               # manoeuvre changes per second (x intensity)
  brake: [3.5, 7.0]                    # hard braking (x intensity)
  boost: [2.0, 3.5]                    # hard acceleration (x intensity)
  speed_lo: [0.2, 0.5]                 # x desired speed: lowest target
  speed_hi: [1.6, 2.2]                 # x desired speed: highest target (bursts past the ego)
  p_brake: 0.4
  p_boost: 0.3                         # the rest: jump to a random target speed
  speed_gain: 1.5                      # 1/s, uncomfortable speed tracking
  min_gap: 1.0                         # emergency car following (vehicles already in its lane)
  time_headway: 0.6

lat_erratic:            # oscillates in lane; changes / aborts lane changes without gap checks
  osc_amplitude: [0.4, 0.8]            # m (x intensity)
  osc_frequency: [0.2, 0.5]            # Hz
  event_rate: [0.1, 0.25]              # lane-change starts per second (x intensity)
  abort_prob: [0.3, 0.6]
  lc_duration: [1.2, 2.2]
  lat_omega: [3.0, 4.5]
  abort_fraction: [0.3, 0.7]           # an aborted change turns back at this fraction
  max_lat_accel: 4.0
