"""ilc-gcs --config FILE.toml: values reach the learner, mistakes are named, defaults are not silent."""
from __future__ import annotations

from pathlib import Path

import pytest

from ilc_gcs.config import ConfigError, load_config


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "gcs.toml"
    p.write_text(text)
    return p


def test_learner_and_gain_values_are_read(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, "[learner]\nlead_samples = [1, 2, 2, 2, 3]\nqfilter_hz = 8.0\n"
                                       "[gains]\nkp_xyz = [2.0, 2.0, 12.0]\n"))
    assert cfg.get("learner", "lead_samples", None) == (1, 2, 2, 2, 3)
    assert cfg.get("learner", "qfilter_hz", None) == 8.0
    assert cfg.get("gains", "kp_xyz", None) == (2.0, 2.0, 12.0)
    assert cfg.get("gains", "kd_xyz", "unset") == "unset"        # not in the file: the caller's default


@pytest.mark.parametrize("text,needle", [
    ("[learner]\nlead_samples = [1, 2]\n", "[learner] lead_samples must be an integer >= 0 or a list of 5"),
    ("[learner]\nlead_samples = -1\n", "lead_samples must be an integer >= 0"),
    ("[gains]\nkp_xyz = [1, 2]\n", "[gains] kp_xyz must be a list of 3"),
    ("[learnr]\nlaw = 'spd'\n", "learnr"),
])
def test_mistakes_name_the_file_section_and_key(tmp_path: Path, text: str, needle: str) -> None:
    with pytest.raises(ConfigError) as exc:
        load_config(_write(tmp_path, text))
    assert needle in str(exc.value) and "gcs.toml" in str(exc.value)


def test_asking_for_an_unknown_key_is_an_error_not_a_default(tmp_path: Path) -> None:
    cfg = load_config(_write(tmp_path, "[learner]\nlaw = 'spd'\n"))
    with pytest.raises(KeyError, match="lead_sample"):
        cfg.get("learner", "lead_sample", 1)


def test_the_rate_channels_position_gain_is_read_and_checked(tmp_path: Path) -> None:
    from ilc_gcs.learning.learner_config import LearnerConfig
    cfg = load_config(_write(tmp_path, "[learner]\nvelocity_noise_rate_position_gain_1_s = 0\n"))
    assert cfg.get("learner", "velocity_noise_rate_position_gain_1_s", None) == 0
    assert cfg.overlay("learner", LearnerConfig(), ("velocity_noise_rate_position_gain_1_s",)
                       ).velocity_noise_rate_position_gain_1_s == 0
    assert LearnerConfig().velocity_noise_rate_position_gain_1_s == 3.0
    with pytest.raises(ValueError, match="velocity_noise_rate_position_gain_1_s"):
        LearnerConfig(velocity_noise_rate_position_gain_1_s=-1.0)


def test_the_noisy_free_learning_gain_is_read_and_checked(tmp_path: Path) -> None:
    from ilc_gcs.learning.learner_config import LearnerConfig
    cfg = load_config(_write(tmp_path, "[learner]\ncapped_noisy_free_learning_gain = 0.3\n"))
    assert cfg.overlay("learner", LearnerConfig(), ("capped_noisy_free_learning_gain",)
                       ).capped_noisy_free_learning_gain == 0.3
    assert LearnerConfig().capped_noisy_free_learning_gain == 0.5
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="capped_noisy_free_learning_gain"):
            LearnerConfig(capped_noisy_free_learning_gain=bad)


def test_the_model_residual_gain_is_read_and_checked(tmp_path: Path) -> None:
    from ilc_gcs.learning.learner_config import LearnerConfig
    cfg = load_config(_write(tmp_path, "[learner]\nmodel_residual_gain = 0\n"))
    assert cfg.overlay("learner", LearnerConfig(), ("model_residual_gain",)).model_residual_gain == 0
    assert LearnerConfig().model_residual_gain == 0.2
    with pytest.raises(ValueError, match="model_residual_gain"):
        LearnerConfig(model_residual_gain=2.0)
