"""The stages' terminal output carries no MLflow warning the project knows does not apply: the coloured
"Add type hints to the `predict` method" that MLflow 3 prints when a ``PythonModel`` subclass is defined (the
policy and the dynamics model are validated by their explicit tensor signatures)."""

import os
import subprocess
import sys

from tests.conftest import ROOT

HINT = "Add type hints to the `predict` method"
PLAIN = """
import mlflow
class Plain(mlflow.pyfunc.PythonModel):
    def predict(self, context, model_input):
        return model_input
"""


def test_the_project_models_define_without_mlflows_type_hint_warning():
    """One interpreter: the project's two models are defined first, then a plain one (MLflow does warn for it, in
    colour: the check can fail)."""
    code = ("import sys, pipeline.policy.mlflow_model, pipeline.dynamics.mlflow_model\n"
            "print('--- plain', file=sys.stderr, flush=True)\n" + PLAIN)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MLFLOW_DISABLE_TELEMETRY": "true"}
    err = subprocess.run([sys.executable, "-W", "always", "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True).stderr
    ours, plain = err.split("--- plain")
    assert HINT in plain and "\x1b[33m" in plain
    assert HINT not in ours and "\x1b[" not in ours, ours
