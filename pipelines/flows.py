"""The Prefect flows of mocap-fill, one module each: ingest, train (and retrain), bulk fill.

Import ``pipelines.settings`` and call ``configure()`` before this module (the CLI does).
"""

from pipelines.bulk_fill import fill_flow
from pipelines.ingest import ingest_flow
from pipelines.train import retrain_flow, train_flow

__all__ = ["fill_flow", "ingest_flow", "retrain_flow", "train_flow"]
