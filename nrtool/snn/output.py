"""The HDF5 file written by ``nrtool snn`` (one row per presentation).

Layout (``format = "nrtool-snn"``, ``format_version = 1``)::

    /steps/t_us              int64   (n,)            image timestamp, µs
    /steps/activation        float32 (n, H, W)       activation map a ∈ [0, 1]
    /steps/fst_ms            float32 (n, H, W)       first-spike times, ms (inf = silent)
    /steps/obstacle_mask     bool    (n, H, W)       obstacle points
    /steps/output_spikes     bool    (n, T, C, H, W) output raster
    /steps/phi_img_raw       float64 (n, 2)          (u, v) before clipping
    /steps/phi_img_clipped   float64 (n, 2)          after clipping
    /steps/phi_img           float64 (n, 2)          clipped and history-averaged
    /steps/phi_ee            float64 (n, 3)          end-effector frame (x, y, z)
    /steps/n_input_events    int64   (n,)            raw events in the image's window
    /steps/n_active_pixels   int64   (n,)            nonzero pixels of the SNN input image
    /steps/layer_counts      int64   (n, L + 1)      spikes per layer, input first
    /steps/synops            int64   (n,)            synaptic additions
    /steps/compute_ms        float64 (n,)            encode + network time per presentation
    root attributes: format, format_version, producer, source, backend, device, seed,
        weight_seed, layer_names (JSON), config_json (the full snn + decode config).

Written to a temporary name in the destination folder and renamed when complete; the large
datasets are gzip-compressed by default (``blosc-lz4`` or ``none`` on
request).
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from nrtool import __version__
from nrtool.errors import WriterError
from nrtool.io.hdf5 import create_h5, read_h5_group

__all__ = ["COMPRESSIONS", "FORMAT_NAME", "FORMAT_VERSION", "read_snn_h5", "write_snn_h5"]

FORMAT_NAME = "nrtool-snn"
FORMAT_VERSION = 1
COMPRESSIONS = ("gzip", "blosc-lz4", "none")


def _filters(compression: str | None) -> dict[str, Any]:
    """h5py ``create_dataset`` keywords for the large (≥ 3-D) datasets."""
    if compression in (None, "none"):
        return {}
    if compression == "gzip":
        return {"compression": "gzip", "shuffle": True}
    if compression == "blosc-lz4":
        import hdf5plugin

        return dict(hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE))
    msg = f"compression must be one of {', '.join(COMPRESSIONS)}, got {compression!r}"
    raise WriterError(msg)


def write_snn_h5(
    path: str | Path,
    steps: Mapping[str, NDArray[Any]],
    attrs: Mapping[str, Any],
    *,
    compression: str | None = "gzip",
) -> Path:
    """Write the per-step datasets and attributes atomically.

    Args:
        path: destination file (replaced only once the new one is complete).
        steps: name → array with the presentation index first.
        attrs: root attributes (str, numbers; dicts and lists are stored as JSON).
        compression: filter of the large (≥ 3-D) datasets: ``"gzip"`` (default: any HDF5
            reader), ``"blosc-lz4"`` (needs hdf5plugin to read) or ``"none"``.

    Raises:
        WriterError: the file cannot be written, or an unknown compression.
    """
    dest = Path(path)
    filters = _filters(compression)
    with create_h5(dest, "SNN result") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["producer"] = f"nrtool {__version__}"
        for k, v in attrs.items():
            f.attrs[k] = json.dumps(v) if isinstance(v, (dict, list, tuple)) else v
        g = f.create_group("steps")
        for name, arr in steps.items():
            a = np.asarray(arr)
            big = a.ndim >= 3 and a.size > 4096
            g.create_dataset(name, data=a, **(filters if big else {}))
    return dest


def read_snn_h5(path: str | Path) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """Read a file written by :func:`write_snn_h5`.

    Returns:
        ``(steps, attrs)``; JSON attributes are decoded.

    Raises:
        ReaderError: not such a file.
    """
    import hdf5plugin  # noqa: F401 - registers the Blosc filter for blosc-lz4 files

    steps, raw = read_h5_group(path, format_name=FORMAT_NAME, group="steps", what="SNN result")
    attrs: dict[str, Any] = {}
    for k, val in raw.items():
        if isinstance(val, str) and val[:1] in "[{":
            with contextlib.suppress(json.JSONDecodeError):
                val = json.loads(val)
        attrs[k] = val
    return steps, attrs
