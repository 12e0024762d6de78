"""Benchmarks of the generic ILC engine on systems other than the quadrotor (thesis sec. 4.3)."""
