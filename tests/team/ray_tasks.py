"""Run by ``tests/team/test_ray.py`` inside the Ray cluster's network namespace: ``fan_out`` over tasks that
succeed, raise, and kill their worker; prints one line, ``RESULT <json>``. The task is defined here, in
``__main__``, so Ray ships it by value (the workers need not import the tests)."""

import json
import math
import os
import sys
import time

from pipeline.fanout import Failed, fan_out


def root_and_node(x):
    """``(sqrt(x), the node the task ran on)``; ``die`` ends the worker process, a negative ``x`` raises."""
    import ray

    if x == "die":
        os._exit(3)
    time.sleep(0.5)  # long enough that both one-CPU nodes take tasks
    return math.sqrt(x), ray.get_runtime_context().get_node_id()


if __name__ == "__main__":
    items = [(4,), (-1,), ("die",), *[(float(k * k),) for k in range(3, 11)]]
    done = fan_out(root_and_node, items, sys.argv[1], progress=False, batch=1)  # a task per item
    print("RESULT", json.dumps([{"failed": r.error} if isinstance(r, Failed) else r for r in done]))
