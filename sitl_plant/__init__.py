"""sitl_plant: a simulated quadrotor autopilot that speaks MAVLink 2 like PX4 or ArduCopter SITL.

The README's Architecture section shows its parts.
"""
