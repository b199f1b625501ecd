# Reactive-Controller baseline (paper V-A-1): rules on the distances to neighbouring
# vehicles, no model of the others. Keys = cidjax.baselines.ReactiveConfig fields (all
# required). Gaps are bumper to bumper, m; v = ego speed, m/s.
desired_speed_factor: 1.0     # x road speed limit
stop_gap_m: 3.0               # gap ahead under which the target speed is 0
near_gap_m: 8.0               # slow down while gap < near_gap_m + near_headway_s * v
near_headway_s: 0.8
far_gap_m: 12.0               # speed up while gap >= far_gap_m + far_headway_s * v
far_headway_s: 1.5            #   (keep the current speed in between)
brake_decel: 3.0              # m/s^2, slowdown rate
accel: 1.5                    # m/s^2, speed-up rate
block_gap_m: 15.0             # blocked: gap < block_gap_m + block_headway_s * v ...
block_headway_s: 2.0
speed_margin: 1.0             # ... and what is ahead slower than desired - this (m/s)
side_lead_gap_m: 10.0         # side lane clear ahead: lead gap >= this + headway * v
side_lead_headway_s: 0.5
side_lag_gap_m: 2.0           # clear behind: lag gap >= this + time_gap * v_lag
side_lag_time_gap_s: 0.5      #   + headway * closing speed max(0, v_lag - v)
side_lag_headway_s: 1.5
min_lane_room_m: 50.0         # never change into a lane that drops within this
lane_margin_m: 0.3            # lateral overlap above which a vehicle counts in a lane
lateral_lookahead_s: 1.0      # ... or will overlap within this time at its lateral speed
min_time_between_changes_s: 4.0
return_to_destination: true   # move back toward the destination lane when clear
destination_stop_distance_m: 100.0  # per lane to cross: the goal is an obstacle
command_horizon_s: 2.0        # s a speed change is commanded over (target = v + a * this)
