"""protocol: the contract the plant and the ground station both import; it imports neither.

Frames, types, the MAVLink profile, records, Zenoh keys and configuration.
"""
