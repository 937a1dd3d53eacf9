"""The MLflow pyfunc model of mocap-fill, logged as code (MLflow "models from code") so that
loading it never unpickles anything: the weights are the plain model directory."""

from __future__ import annotations

import mlflow.pyfunc
import numpy as np
import pandas as pd


class MocapFillModel(mlflow.pyfunc.PythonModel):
    """pyfunc face of a mocap-fill model: predict takes one take as a DataFrame in the long
    format of mocap_core.io.parquet (frame, marker, x, y, z; NaN where missing) and returns it
    filled, with ``filled`` and ``std_mm`` columns."""

    def load_context(self, context) -> None:
        from mocap_core.fillers.adaptive import AdaptiveFiller
        from mocap_core.io.model_store import load_model

        self.model = load_model(context.artifacts["model_dir"])
        self.filler = AdaptiveFiller(prior_model=self.model)

    def predict(self, context, model_input: pd.DataFrame, params=None) -> pd.DataFrame:
        from mocap_core.take import Take

        labels = list(self.model.marker_set_.labels)
        frames = np.sort(model_input["frame"].unique())
        index = pd.MultiIndex.from_product([frames, labels], names=["frame", "marker"])
        table = model_input.assign(marker=model_input["marker"].astype(str)).set_index(["frame", "marker"])
        table = table.reindex(index)
        xyz = table[["x", "y", "z"]].to_numpy(dtype=np.float64).reshape(len(frames), len(labels), 3)
        rate = float((params or {}).get("frame_rate", 120.0))
        take = Take(positions=xyz, marker_set=self.model.marker_set_, frame_rate=rate)
        result = self.filler.fill(take)
        out = pd.DataFrame(
            {
                "frame": np.repeat(frames, len(labels)),
                "marker": np.tile(labels, len(frames)),
            }
        )
        filled = result.take.positions.reshape(-1, 3)
        out["x"], out["y"], out["z"] = filled[:, 0], filled[:, 1], filled[:, 2]
        out["filled"] = result.filled.ravel()
        out["std_mm"] = result.std_mm.ravel()
        return out


mlflow.models.set_model(MocapFillModel())
