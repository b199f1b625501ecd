name: normal-queue
description: >
  A queue of slow normal drivers in the lane beside the ego's (traffic waiting for an
  exit, a congested merge): the ego's own lane is free. A planner that believes the
  queued cars may swerve into its lane slows to their speed beside them.
road:
  num_lanes: 2
  length: 500.0
  speed_limit: 10.0
  goal_x: 450.0
  dest_lane: 1
ego:
  x: 20.0
  lane: 1
  speed: {uniform: [7.0, 9.0]}
vehicles:
  - {style: NORMAL, lane: 0, x: {uniform: [35.0, 45.0]}, speed: 3.0, desired_speed: {uniform: [3.0, 4.5]}}
  - {style: NORMAL, lane: 0, x: {uniform: [58.0, 68.0]}, speed: 3.0, desired_speed: {uniform: [3.0, 4.5]}}
  - {style: NORMAL, lane: 0, x: {uniform: [81.0, 91.0]}, speed: 3.0, desired_speed: {uniform: [3.0, 4.5]}}
  - {style: NORMAL, lane: 0, x: {uniform: [104.0, 114.0]}, speed: 3.0, desired_speed: {uniform: [3.0, 4.5]}}
  - {style: NORMAL, lane: 0, x: {uniform: [127.0, 137.0]}, speed: 3.0, desired_speed: {uniform: [3.0, 4.5]}}
  - {style: NORMAL, lane: 0, x: {uniform: [150.0, 160.0]}, speed: 3.0, desired_speed: {uniform: [3.0, 4.5]}}
  - {style: NORMAL, lane: 1, x: {uniform: [120.0, 200.0]}, speed: 7.0, desired_speed: {uniform: [7.0, 9.0]}}
