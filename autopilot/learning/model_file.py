"""Save and load a trained `DynamicsModel` as a portable .npz file (no pickle).

Layout of the file: a `header` entry holding UTF-8 JSON (format name, version, the dynamics
layout with state/action names, dt and composition, each GP's theta), plus, for GP number k,
arrays `gp{k}/x_mean`, `x_std`, `inducing_std`, `theta`, `mean_weights`, `Lu_inv`,
`LB_inv_Lu_inv` (and `linear_weights` for a linear prior mean) and the scalars in the header,
and the model check's report (`check`); `data_min` / `data_max` bound the training data.
Everything prediction needs is stored, so the file predicts on its own.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from autopilot.learning.dynamics import DynamicsLayout, DynamicsModel
from autopilot.learning.fitc import FitcPredictor

FORMAT_NAME = "autopilot.dynamics_model"
FORMAT_VERSION = 1
GP_ARRAYS = ("x_mean", "x_std", "inducing_std", "theta", "mean_weights", "Lu_inv", "LB_inv_Lu_inv")


class ModelFileError(ValueError):
    """A model file that is missing, malformed, foreign or of an unsupported version."""


def save_model(model: DynamicsModel, path: str | Path) -> Path:
    """Write `model` to `path` (.npz appended if missing); returns the path written."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz")
    header = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "layout": model.layout.to_dict(),
        "check": model.check,
        "gps": [
            {"y_mean": gp.y_mean, "y_std": gp.y_std, "nlml_per_point": gp.info.nlml_per_point if gp.info else None}
            for gp in model.gps
        ],
    }
    arrays = {"header": np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)}
    arrays["data_min"], arrays["data_max"] = model.data_min, model.data_max
    for k, gp in enumerate(model.gps):
        for name in GP_ARRAYS:
            arrays[f"gp{k}/{name}"] = getattr(gp, name)
        if gp.linear_weights is not None:
            arrays[f"gp{k}/linear_weights"] = gp.linear_weights
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return path


def load_model(path: str | Path) -> DynamicsModel:
    """Read a model written by `save_model`. Raises ModelFileError with what was wrong."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except ValueError as e:
        if "pickle" in str(e):  # numpy's own words suggest allow_pickle=True, which would run the file's code
            raise ModelFileError(
                f"{path}: not a model file written by `autopilot train` (it holds Python objects, which are never "
                "loaded)"
            ) from None
        raise ModelFileError(f"{path}: not a model file written by `autopilot train`: {e}") from None
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise ModelFileError(
            f"{path}: not a model file written by `autopilot train` (not a readable .npz: {e})"
        ) from None
    if "header" not in data:
        raise ModelFileError(f"{path}: not an autopilot model file (no header)")
    try:
        header = json.loads(bytes(data["header"]).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelFileError(f"{path}: header is not valid JSON: {e}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{path}: not an autopilot dynamics model (format {header.get('format')!r})")
    if header.get("version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: unsupported model file version {header.get('version')!r} (this is {FORMAT_VERSION})"
        )
    try:
        layout = DynamicsLayout.from_dict(header["layout"])
        gps = []
        for k, meta in enumerate(header["gps"]):
            arrs = {name: np.asarray(data[f"gp{k}/{name}"], dtype=float) for name in GP_ARRAYS}
            if f"gp{k}/linear_weights" in data:
                arrs["linear_weights"] = np.asarray(data[f"gp{k}/linear_weights"], dtype=float)
            gps.append(FitcPredictor(y_mean=float(meta["y_mean"]), y_std=float(meta["y_std"]), **arrs))
        check = header.get("check")
        if check is not None and not isinstance(check, dict):
            raise TypeError("the model check must be a JSON object")
        model = DynamicsModel(layout, tuple(gps), data["data_min"], data["data_max"], check)
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"{path}: malformed model file: {type(e).__name__}: {e}") from None
    for k, gp in enumerate(model.gps):
        m, d = gp.inducing_std.shape
        shapes_ok = gp.x_mean.shape == (d,) and gp.mean_weights.shape == (m,) and gp.Lu_inv.shape == (m, m)
        shapes_ok = shapes_ok and (gp.linear_weights is None or gp.linear_weights.shape == (d,))
        arrays_ok = all(np.all(np.isfinite(getattr(gp, n))) for n in GP_ARRAYS) and np.all(np.isfinite(gp.linear))
        if not shapes_ok or not arrays_ok:
            raise ModelFileError(f"{path}: GP {k} has inconsistent or non-finite arrays")
    return model
