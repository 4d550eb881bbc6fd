"""ReinVBC: offline model-based RL for vehicle braking control."""
