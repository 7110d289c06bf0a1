"""LiveReference: the one reference model behind `offboard run --live` (API; to be implemented).

A `flightspec.reference.Reference` whose four axis signals are piecewise polynomials that grow
as inputs arrive: the stack samples it like any scenario reference (eta_d, eta_d', eta_d'' in
the controllers' frame, ENU, z up, psi CCW from east), so every controller flies live input.
Each new input starts from the reference's own state at the time it is applied (position,
velocity and acceleration continuous: C2), so the NMPC never sees a step.
"""
