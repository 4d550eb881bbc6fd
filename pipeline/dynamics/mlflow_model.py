"""The dynamics model as an MLflow pyfunc "model from code": weights and config are artefacts, nothing pickled.

Input (named tensors): ``window (B, h, 18)`` contract-unit observations, ``u (B, 4)`` valve codes,
``driver_next (B, 18)`` (its operational channels are read). Output: the next observation ``(B, 18)``.
"""

from __future__ import annotations

import mlflow
import numpy as np
import torch


class DynamicsPyfunc(mlflow.pyfunc.PythonModel):
    #: validated by the explicit tensor signature it is logged with (named tensors, which MLflow's type-hint
    #: validation cannot express); MLflow's own switch for such models, so that defining the class does not print
    #: its coloured "add type hints to predict" warning on every log and load
    _skip_type_hint_validation = True

    def load_context(self, context) -> None:
        from pathlib import Path

        from pipeline.dynamics.checkpoint import load

        self.model = load(Path(context.artifacts["model_dir"]))

    def predict(self, context, model_input, params=None) -> np.ndarray:
        window = torch.as_tensor(np.asarray(model_input["window"], dtype=np.float32))
        u = torch.as_tensor(np.asarray(model_input["u"], dtype=np.int64))
        driver = torch.as_tensor(np.asarray(model_input["driver_next"], dtype=np.float32))
        with torch.no_grad():
            state = self.model.warm_up(window)
            nxt, _, _ = self.model.predict(state, window[:, -1], u, driver)
        return nxt.numpy()


mlflow.models.set_model(DynamicsPyfunc())
