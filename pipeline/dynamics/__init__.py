"""The learned vehicle dynamics model: a causal graph of four GRU modules with Gaussian heads (ReinVBC)."""
