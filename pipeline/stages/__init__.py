"""DVC stage entry points: each reads its config, calls the library, writes outputs, logs to MLflow."""
