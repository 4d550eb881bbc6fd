"""The braking policy: discrete soft actor-critic trained inside the learned dynamics model (ReinVBC)."""
