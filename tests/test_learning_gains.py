"""Learning gains apart from the feedback gains (ilc_gcs.learning.gains, LearnerConfig.feedback_learning):
in-process runs of the physical plant with eq. 5.2 (each iteration ~0.1 s once the kernels are cached)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_gcs.config import ConfigError, load_config
from ilc_gcs.learning.quad_learner import LearnerConfig, LearningGains, QuadLearner
from ilc_gcs.missions import get_mission
from ilc_gcs.runner.inprocess import InProcessRunner

FEEDBACK_ONLY = dict(feedback_learning=0.0)


def fly(mission: str, iterations: int, config: LearnerConfig) -> tuple[QuadLearner, list[float]]:
    traj = get_mission(mission)
    learner = QuadLearner(traj, config)
    runner = InProcessRunner(learner, traj.sample(np.array([0.0])).pos_m[0])
    return learner, [r.outcome.summary.max_position_error_m for r in runner.run(iterations)]


def test_default_is_the_thesis_online_law() -> None:
    learner = QuadLearner(get_mission("takeoff"))
    assert not any(learner.law.gains.kp_off) and not any(learner.law.gains.kd_off)
    assert learner.config.feedback_learning == 1.0


def test_feedback_only_learns_nothing() -> None:
    learner, _ = fly("xy", 2, LearnerConfig(**FEEDBACK_ONLY))
    assert learner.memory.u[:, 0] == pytest.approx(9.81, abs=1e-9)
    assert np.abs(learner.memory.u[:, 1:]).max() < 1e-9


def test_learning_gains_learn_without_the_feedback() -> None:
    """The feedback only stabilizes; the offline learning gains (eq. 4.3) alone take the X-Y mission
    from 9 cm below 1 mm by iteration 5."""
    cfg = LearnerConfig(**FEEDBACK_ONLY, learning=LearningGains((2.0, 2.0, 12.0), (2.0, 2.0, 3.0)))
    learner, e = fly("xy", 5, cfg)
    assert e[0] > 0.05 and e[4] < 1e-3, e
    assert any(learner.law.gains.kp_off)


@pytest.mark.parametrize("make", [lambda: LearnerConfig(feedback_learning=1.5),
                                  lambda: LearnerConfig(feedback_learning=-0.1),
                                  lambda: LearningGains((1.0, 1.0, 1.0), (1.0, 1.0, float("nan"))),
                                  lambda: LearningGains((1.0, 1.0), (1.0, 1.0, 1.0))])
def test_bad_learning_settings_are_rejected(make) -> None:
    with pytest.raises(ValueError):
        make()


def test_config_keys(tmp_path: Path) -> None:
    good = tmp_path / "good.toml"
    good.write_text("[learner]\nfeedback_learning = 0.5\nlearning_kp_xyz = [1.0, 1.0, 6.0]\n")
    cfg = load_config(good)
    assert cfg.get("learner", "learning_kp_xyz", None) == (1.0, 1.0, 6.0)
    bad = tmp_path / "bad.toml"
    bad.write_text("[learner]\nlearning_kd_xyz = [1.0, 2.0]\n")
    with pytest.raises(ConfigError, match="learning_kd_xyz"):
        load_config(bad)
