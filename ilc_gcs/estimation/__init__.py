"""State and noise estimation for the learner: what it feeds on instead of raw telemetry samples.

* :mod:`.noise`: the measurement-noise level estimated from the data (differences of the measured
  position and velocity against the commanded acceleration, robust to outliers);
* :mod:`.kalman`: an online Kalman filter per axis on position, velocity and an acceleration bias,
  at the control rate, its steady-state gain from scipy's discrete algebraic Riccati solver;
* :mod:`.repeat`: whether the disturbance repeats (the unexplained acceleration, iteration to iteration);
* :mod:`.iteration`: the iteration-domain estimate of the repeating input correction (after
  Mueller, Schoellig and D'Andrea 2012): the learning gain from the data, and forgetting.
"""
from .iteration import IterationEstimator, IterationSettings
from .kalman import AxisKalman, EstimatorSettings, StateEstimator
from .noise import NoiseEstimate, NoiseMeter
from .repeat import RepeatMeter, RepeatSettings

__all__ = ["AxisKalman", "EstimatorSettings", "IterationEstimator", "IterationSettings", "NoiseEstimate",
           "NoiseMeter", "RepeatMeter", "RepeatSettings", "StateEstimator"]
