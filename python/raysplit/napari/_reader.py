"""The napari reader: any volume :meth:`raysplit.Volume.load` reads, as an Image layer."""

from __future__ import annotations

import os
import pathlib

import numpy as np

ENDINGS = (
    ".nrrd",
    ".nhdr",
    ".nii",
    ".nii.gz",
    ".hdr",
    ".img",
    ".tif",
    ".tiff",
    ".npy",
    ".raw",
    ".cvol",
    ".dat",
    ".dcm",
)


def get_reader(path):
    """The reader of ``path`` (a file raysplit reads, or a DICOM folder), else None."""
    if isinstance(path, list):
        if len(path) != 1:
            return None
        path = path[0]
    p = str(path)
    if os.path.isdir(p) or p.lower().endswith(ENDINGS):
        return read
    if p.lower().endswith(".json") and _is_sidecar(p):
        return read
    return None


def _is_sidecar(p):
    """Whether a JSON file is a raw volume's sidecar (not a scene or any other JSON)."""
    import json

    try:
        with open(p, encoding="utf-8") as f:
            d = json.load(f)
    except (OSError, ValueError):
        return False
    return isinstance(d, dict) and "volume" not in d and any(k in d for k in ("shape", "dims", "dtype"))


def read(path):
    """``[(data, metadata, "image")]``: the volume's values (z, y, x) with its spacing as
    ``scale`` and origin as ``translate``, both in napari's (z, y, x) order."""
    import raysplit as rs

    if isinstance(path, list):
        path = path[0]
    vol = rs.Volume.load(path)
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    name = pathlib.Path(path).name
    for ending in (".nii.gz", *ENDINGS, ".json"):
        if name.lower().endswith(ending):
            name = name[: -len(ending)]
            break
    meta = {
        "name": name or "volume",
        "scale": (sz, sy, sx),
        "translate": (oz, oy, ox),
        "metadata": {"raysplit_path": str(path)},
    }
    return [(np.asarray(vol.data), meta, "image")]
