"""What both programs read: the user's vehicle and scenario files (and CSV trajectories),
references and disturbance profiles, and the ROS 2 wire conventions both publish with
(`quadsim.ros2`). Shared on purpose so the companion (`offboard`) and the simulated vehicle
(`sitl_plant`) interpret a file, and write a ROS 2 message, identically; neither imports the other."""
