"""The plain ILC library: laws, schedules, Q-filter, memory, the quadrotor outer loop (no link or process code)."""
