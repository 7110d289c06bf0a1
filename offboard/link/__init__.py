"""MAVLink session: codec (pure), connection (sockets), session (the vehicle state machine).

MavlinkConnection(url) --bytes--> VehicleSession.update() --typed values--> loop
                      <--messages-- codec.build_* <--setpoints/commands--

VehicleSession is a facade over small parts (autopilot, peers, vehicle, commands, streams,
timesync, outbox; session.py maps them); setup.py runs the checks before anything is commanded.
"""
