"""What both programs read: the user's vehicle and scenario files, references and
disturbance profiles. Shared on purpose so the companion (`offboard`) and the simulated
vehicle (`sitl_plant`) interpret a file identically; neither imports the other."""
