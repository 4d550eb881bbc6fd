"""The braking policy as an MLflow pyfunc "model from code": weights and config are artefacts, nothing pickled.

Input: ``window (B, h, 18)`` float32 observations in contract units (oldest first). Output: valve codes
``(B, 4)`` int64 in wheel order fl, fr, rl, rr (contract action codes). One window carries no history, so the
heading error since brake onset that a heading policy's actor and the yaw guard take is 0 here: on the car, run the
deployment bundle's controller (``reinvbc pull``), which integrates it.
"""

from __future__ import annotations

import mlflow
import numpy as np


class PolicyPyfunc(mlflow.pyfunc.PythonModel):
    #: validated by the explicit tensor signature it is logged with (named tensors, which MLflow's type-hint
    #: validation cannot express); MLflow's own switch for such models, so that defining the class does not print
    #: its coloured "add type hints to predict" warning on every log and load
    _skip_type_hint_validation = True

    def load_context(self, context) -> None:
        from pathlib import Path

        from pipeline.policy.checkpoint import load

        self.policy = load(Path(context.artifacts["policy_dir"]))

    def predict(self, context, model_input, params=None) -> np.ndarray:
        window = model_input["window"] if isinstance(model_input, dict) else model_input
        return self.policy.act(np.asarray(window, dtype=np.float32))


mlflow.models.set_model(PolicyPyfunc())
