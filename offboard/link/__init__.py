"""MAVLink session: codec (pure), connection (sockets), session (the vehicle state machine).

MavlinkConnection(url) --bytes--> VehicleSession.update() --typed values--> loop
                      <--messages-- codec.build_* <--setpoints/commands--
"""
