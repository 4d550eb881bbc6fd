"""Batched full-vehicle braking simulator: our stand-in for the paper's test car and HIL rig."""
