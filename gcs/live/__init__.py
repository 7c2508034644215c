"""The live loop: the closed loop over real MAVLink links."""
