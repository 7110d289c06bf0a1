"""sitl_plant: a PX4-like (or ArduPilot-like) simulated quadrotor over MAVLink 2 / UDP.

The bundled vehicle users fly before a real one. It never imports `offboard`: the
contract is the wire (docs/mavlink.md).

    cli.py       argument parsing; builds everything from the vehicle + scenario files
      |
    loop.py      SimLoop: clock -> physics steps -> vehicle timers -> messages -> streams
      |   \\
      |    handlers.py   MavlinkHandlers: what each received message does
      |    messages.py   MessageBuilder: each message the vehicle sends, from its state
      |    outbox.py     Outbox: per-link streams, announcements (HEARTBEAT, STATUSTEXT, EVENT)
      |    endpoint.py   UdpLink / TcpServerLink: sockets, pymavlink codec, peer tracking
      |    streams.py    RateScheduler: per-link message rates in simulation time
      |    disturbance_cache.py, truth_log.py   d(t) evaluated ahead; the --truth-log CSV
    modes.py     Vehicle: arming, PX4 / ArduPilot modes, setpoints, failsafes -> mu
      |    personas.py    PX4 / ArduPilot numbers, and how a state shows on the wire
      |    setpoints.py   SetpointStream: the companion's setpoints, offboard loss, GUID_TIMEOUT
      |    behaviours.py  ModeBehaviours: what each mode does (state -> mu)
      |    autopilot.py   the persona's own position loop and take-off handling
    physics.py   Plant: eq. (40) as four scalar equations, RK4 at a fixed step, ground
    frames.py    ENU/FLU <-> NED/FRD, yaw wrap (duplicated from offboard on purpose)

physics, frames, modes (and its parts), messages and streams do no I/O and are unit-tested alone; loop,
outbox and endpoint do the I/O. The truth (applied disturbance, true state) goes to tools on the
GCS link (DEBUG_VECT "DIST_XYZ", "TRUE_POS", "TRUE_VEL"; NAMED_VALUE_FLOAT "dist_yaw",
"true_yaw", "true_omega") and optionally to a CSV (--truth-log), never to the
companion's link.
"""
