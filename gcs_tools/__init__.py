"""Ground-station tools: the paper reproduction, scenario runs, tuning, sweeps and plots."""
