"""ilc_gcs: a ground station that flies a mission again and again over MAVLink and learns after each run."""
