"""The MLflow pyfunc model of mocap-fill, logged as code (MLflow "models from code") so that
loading it never unpickles anything: the weights are the plain model directory."""

from __future__ import annotations

import mlflow.pyfunc
import numpy as np
import pandas as pd


def frame_rate_of(model_input: pd.DataFrame, params: dict) -> float:
    """The take's frame rate: ``params['frame_rate']`` if given (> 0), else from the
    ``time_s`` column; never a silent default, since every time setting follows it."""
    rate = float(params.get("frame_rate") or 0.0)
    if rate > 0:
        return rate
    if "time_s" in model_input:
        times = np.unique(model_input["time_s"].to_numpy(dtype=np.float64))
        steps = np.diff(times)
        if len(steps) and np.median(steps) > 0:
            return float(1.0 / np.median(steps))
    raise ValueError("give the frame rate: params={'frame_rate': HZ} or a time_s column")


def take_from_frame(model_input: pd.DataFrame, marker_set, rate: float):
    """A long table (frame, marker, x, y, z) -> Take; subject prefixes (``Male:LFHD``) are
    stripped, markers outside the set refused by name."""
    from mocap_core.markerset import canonical_label
    from mocap_core.take import Take

    absent = [c for c in ("frame", "marker", "x", "y", "z") if c not in model_input]
    if absent:
        raise ValueError(f"input lacks the column(s) {', '.join(absent)} (frame, marker, x, y, z)")
    labels = list(marker_set.labels)
    markers = model_input["marker"].astype(str).map(canonical_label)
    unknown = sorted(set(markers) - set(labels))
    if unknown:
        raise ValueError(f"markers not in the model's set {marker_set.name!r}: {', '.join(unknown[:10])}")
    frames = np.sort(model_input["frame"].unique())
    index = pd.MultiIndex.from_product([frames, labels], names=["frame", "marker"])
    table = model_input.assign(marker=markers).set_index(["frame", "marker"]).reindex(index)
    xyz = table[["x", "y", "z"]].to_numpy(dtype=np.float64).reshape(len(frames), len(labels), 3)
    return frames, Take(positions=xyz, marker_set=marker_set, frame_rate=rate)


def _nullable(values: np.ndarray) -> pd.Series:
    """Floats with None (JSON null) where missing: MLflow's REST server would write NaN, which
    is not JSON. ``.astype(float)`` gives NaN back in pandas."""
    return pd.Series(values, dtype=object).where(~np.isnan(values), None)


def filled_frame(frames: np.ndarray, result) -> pd.DataFrame:
    labels = list(result.take.labels)
    out = pd.DataFrame({"frame": np.repeat(frames, len(labels)), "marker": np.tile(labels, len(frames))})
    filled = result.take.positions.reshape(-1, 3)
    for axis, name in enumerate("xyz"):
        out[name] = _nullable(filled[:, axis])
    out["filled"] = result.filled.ravel()
    std = result.std_mm.ravel() if result.std_mm is not None else np.full(len(out), np.nan)
    out["std_mm"] = _nullable(std)
    r95 = result.r95_mm.ravel() if result.r95_mm is not None else np.full(len(out), np.nan)
    out["r95_mm"] = _nullable(r95)
    return out


class MocapFillModel(mlflow.pyfunc.PythonModel):
    """pyfunc face of a mocap-fill model: predict takes one take as a DataFrame in the long
    format of mocap_core.io.parquet (frame, marker, x, y, z; NaN where missing; optional
    time_s) and returns it filled, with ``filled``, ``std_mm`` and ``r95_mm`` columns. ``params``:
    ``frame_rate`` and any fill-time setting of the adaptive filler."""

    def load_context(self, context) -> None:
        from mocap_core.io.model_store import load_model

        self.model = load_model(context.artifacts["model_dir"])

    def predict(self, context, model_input: pd.DataFrame, params=None) -> pd.DataFrame:
        from mocap_core.fillers.registry import build_filler

        params = dict(params or {})
        rate = frame_rate_of(model_input, params)
        settings = {k: v for k, v in params.items() if k != "frame_rate"}
        frames, take = take_from_frame(model_input, self.model.marker_set_, rate)
        return filled_frame(frames, build_filler("adaptive", self.model, settings).fill(take))


mlflow.models.set_model(MocapFillModel())
