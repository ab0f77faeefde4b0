"""Trajectory files (``trajectory.h5``, format ``nrtool-trajectory`` v1): write, detect, read.

Layout: ``/trajectory/<field>`` datasets (float64/bool, see
:data:`nrtool.core.trajectory.TRAJECTORY_FIELDS`) plus ``start``/``goal``; optionally
``/perception/<column>`` float64 (m,) datasets, one row per perception iteration of a
closed-loop trial (``nrtool.experiments.trial_stats.PERCEPTION_FIELDS``); root attributes
``format``, ``format_version``, ``reason``, ``pair_names`` (JSON) and ``meta`` (JSON).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from nrtool.core.trajectory import Trajectory
from nrtool.errors import ReaderError
from nrtool.io.hdf5 import create_h5, read_h5_group

__all__ = [
    "TRAJECTORY_FORMAT",
    "is_trajectory_h5",
    "read_perception_h5",
    "read_trajectory_h5",
    "write_trajectory_h5",
]

TRAJECTORY_FORMAT = "nrtool-trajectory"


def write_trajectory_h5(
    path: Path,
    traj: Trajectory,
    perception: Mapping[str, NDArray[np.float64]] | None = None,
) -> Path:
    """Write a trajectory (and optionally its perception table) to HDF5 (temp name + rename).

    Args:
        path: the output file.
        traj: the trajectory.
        perception: float64 (m,) columns for ``/perception``, or None.

    Raises:
        WriterError: the file cannot be written; names ``path``.
    """
    with create_h5(path, "trajectory") as f:
        f.attrs["format"] = TRAJECTORY_FORMAT
        f.attrs["format_version"] = 1
        f.attrs["reason"] = traj.reason
        f.attrs["pair_names"] = json.dumps(list(traj.pair_names))
        f.attrs["meta"] = json.dumps(dict(traj.meta), default=str)
        g = f.create_group("trajectory")
        for name, arr in traj.arrays().items():
            g.create_dataset(name, data=np.asarray(arr))
        if perception is not None:
            pg = f.create_group("perception")
            for name, col in perception.items():
                pg.create_dataset(name, data=np.asarray(col, dtype=np.float64))
    return path


def is_trajectory_h5(path: Path) -> bool:
    """Whether ``path`` is an HDF5 file written by :func:`write_trajectory_h5`."""
    import h5py  # heavy modules load where used (ruff TID253)

    try:
        with h5py.File(path, "r") as f:
            return bool(f.attrs.get("format") == TRAJECTORY_FORMAT)
    except OSError:
        return False


def read_trajectory_h5(path: Path) -> Trajectory:
    """Read a file written by :func:`write_trajectory_h5`.

    Raises:
        ReaderError: not such a file or unreadable.
    """
    arrays, attrs = read_h5_group(
        path, format_name=TRAJECTORY_FORMAT, group="trajectory", what="trajectory"
    )
    try:
        return Trajectory.from_arrays(
            arrays,
            reason=str(attrs["reason"]),
            pair_names=tuple(json.loads(str(attrs["pair_names"]))),
            meta=json.loads(str(attrs["meta"])),
        )
    except (KeyError, ValueError) as err:
        msg = f"{path}: cannot read the trajectory: {err}"
        raise ReaderError(msg) from err


def read_perception_h5(path: Path) -> dict[str, NDArray[np.float64]]:
    """Read the ``/perception`` table of a trajectory file ({} when it has none).

    Returns:
        Column name → float64 (m,) array.

    Raises:
        ReaderError: the file cannot be read.
    """
    import h5py

    try:
        with h5py.File(path, "r") as f:
            if "perception" not in f:
                return {}
            return {k: np.asarray(v[()], dtype=np.float64) for k, v in f["perception"].items()}
    except OSError as err:
        msg = f"{path}: cannot read the trajectory: {err}"
        raise ReaderError(msg) from err
