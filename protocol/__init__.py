"""protocol: the contract the plant and the ground station both import (frames, types, MAVLink profile, records); it imports neither."""
