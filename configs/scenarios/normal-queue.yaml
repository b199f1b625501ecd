name: normal-queue
description: >
  A queue of slow normal drivers waiting for an exit in the lane beside the ego's (they
  keep their lane); the ego's own lane is free. A planner that believes the queued cars
  may swerve into its lane stays behind them at their speed.
road:
  num_lanes: 2
  length: 500.0
  speed_limit: 12.0
  goal_x: 450.0
  dest_lane: 1
ego:
  x: 20.0
  lane: 1
  speed: {uniform: [8.0, 10.0]}
vehicles:   # the queue: 5 m/s, about 20 m bumper to bumper, from 35 m to 205 m
  - {style: NORMAL, lane: 0, x: {uniform: [34.0, 38.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [58.0, 62.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [82.0, 86.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [106.0, 110.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [130.0, 134.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [154.0, 158.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [178.0, 182.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 0, x: {uniform: [202.0, 206.0]}, speed: 5.0, desired_speed: 5.0, keeps_lane: true}
  - {style: NORMAL, lane: 1, x: {uniform: [120.0, 200.0]}, speed: 10.0, desired_speed: {uniform: [10.0, 12.0]}}
