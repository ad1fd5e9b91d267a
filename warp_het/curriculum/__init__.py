"""The curriculum: stages, evaluation tables, the het -> seq / col pipeline, MLflow tracking, checkpoints, artifacts."""
