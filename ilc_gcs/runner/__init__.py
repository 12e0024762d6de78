"""The in-process runner: the learner against the plant model in one process, through the same Learner seam."""
