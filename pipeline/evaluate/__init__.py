"""Closed-loop evaluation of braking controllers: result tables like the paper's, and the promotion gate."""
