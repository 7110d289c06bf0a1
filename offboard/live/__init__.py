"""Live input: goals, trajectories, hold and land requests arriving while the vehicle flies.

    commands.py   what may be asked (Goal, Trajectory, Hold, Land), the answers (Ack, LiveState),
                  parsing and the refusals (pure)
    reference.py  LiveReference: one reference model every controller flies, C2-continuous from
                  one input to the next, within the vehicle's limits (pure math)
    inbox.py      the Zenoh side: commands in, acknowledgements and state out (I/O)
    ros2.py       the ROS 2 side over rmw_zenoh: goal_pose and plan in, state out (I/O)

Positions arrive in the autopilot's local NED frame (metres, as LOCAL_POSITION_NED); the
reference model works in the controllers' frame (ENU, z up): offboard.frames converts, once.
"""
