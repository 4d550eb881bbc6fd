"""Actors with random output layers, for tests that need an untrained actor whose choices vary with the state
(a new ``Actor`` starts with a zero output layer: the uniform policy, choice 0 everywhere)."""

from __future__ import annotations

from pipeline.policy.nets import Actor


def random_actor(n_in: int, hidden: tuple[int, ...], net: str = "joint") -> Actor:
    """An ``Actor`` whose output layer has torch's default random initialisation."""
    actor = Actor(n_in, hidden, net)
    actor.output_layer.reset_parameters()
    return actor
