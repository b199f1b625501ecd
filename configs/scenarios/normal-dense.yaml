name: normal-dense
kind: traffic
description: >
  Dense, slow normal traffic in which the ego must change lanes through traffic to reach
  its destination: its lane drops, or its destination is two lanes across. Treating the
  normal drivers as erratic (larger gaps, more caution) costs time here.
roads:
  - num_lanes: 2            # the ego's right lane drops at 220 m; destination the left lane
    length: 600.0
    speed_limit: 10.0
    lane_start_x: [0.0, 0.0]
    lane_end_x: [220.0, 600.0]
    goal_x: 550.0
    dest_lane: 1
  - num_lanes: 3            # destination two lanes across
    length: 600.0
    speed_limit: 10.0
    goal_x: 550.0
    dest_lane: 2
  - num_lanes: 3            # the right lane drops at 220 m; destination the middle lane
    length: 600.0
    speed_limit: 9.0
    lane_start_x: [0.0, 0.0, 0.0]
    lane_end_x: [220.0, 600.0, 600.0]
    goal_x: 550.0
    dest_lane: 1
ego:
  x: 40.0
  lane: 0
  speed: {uniform: [5.0, 8.0]}
traffic:
  count: 11
  x: [-30.0, 170.0]         # m relative to the ego's start
  speed_factor: {uniform: [0.5, 0.8]}
  min_spacing: 6.0          # m bumper to bumper in a lane at the start
