"""The MAVLink fly runner of ``ilc-gcs fly``."""
from ilc_gcs.fly.runner import FlyResult, FlyRunner, IterationAborted, IterationSink, SafetyOptions

__all__ = ["FlyResult", "FlyRunner", "IterationAborted", "IterationSink", "SafetyOptions"]
