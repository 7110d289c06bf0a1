"""ROS 2 over Zenoh without a ROS install: what rmw_zenoh (ROS 2's Zenoh middleware) puts on the wire.

    rmw_zenoh.py   key expressions, liveliness tokens, QoS strings, the per-sample attachment,
                   and Ros2Node: a zenoh session seen by the ROS 2 graph as one node
    messages.py    standard ROS 2 messages (nav_msgs, geometry_msgs, tf2_msgs, diagnostic_msgs)
                   built from the model frames and serialised to CDR by `rosbags`

Shared by the companion (offboard/telemetry/ros2_sink.py) and the simulated vehicle
(sitl_plant/ros2.py), which never import each other. Topics, keys and frames: docs/telemetry.md.
Needs the `ros2` extra (rosbags, xxhash); importing this package alone does not.
"""
