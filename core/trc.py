"""TRC marker trajectories (OpenSim / Pose2Sim), tab separated, metres.

Layout written (and expected when reading)::

    PathFileType  4  (X/Y/Z)  take.trc
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    30  30  40  15  m  30  1  40
    Frame#  Time  name1 (3 columns)  name2 ...
            X1 Y1 Z1 X2 Y2 Z2 ...
    (blank line)
    1  0.00000  x y z ...

An empty cell is a missing marker (NaN in memory).
"""
from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .errors import MocapInputError
from .fileio import atomic_write_text

if TYPE_CHECKING:
    from numpy.typing import ArrayLike


def write_trc(path: str | os.PathLike, names: Sequence[str], positions: ArrayLike, fps: float, first_frame: int = 1,
              units: str = "m") -> None:
    """Write marker trajectories.

    Parameters
    ----------
    path : str
    names : sequence of str, length J
    positions : array (F, J, 3), in ``units``; NaN = missing (written as empty cells)
    fps : float
    first_frame : int, frame number of the first row (TRC frames are 1-based)
    """
    P = np.asarray(positions, dtype=float)
    if P.ndim != 3 or P.shape[1] != len(names) or P.shape[2] != 3:
        raise ValueError(f"positions must be (F, {len(names)}, 3), got {P.shape}")
    F, J, _ = P.shape
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{os.path.basename(path)}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
        f"{fps:g}\t{fps:g}\t{F}\t{J}\t{units}\t{fps:g}\t{first_frame}\t{F}",
        "Frame#\tTime\t" + "\t".join(n + "\t\t" for n in names).rstrip("\t"),
        "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(J)),
        "",
    ]
    for f in range(F):
        cells = [str(first_frame + f), f"{f / fps:.5f}"]
        for j in range(J):
            p = P[f, j]
            if np.all(np.isfinite(p)):
                cells += [f"{p[0]:.6f}", f"{p[1]:.6f}", f"{p[2]:.6f}"]
            else:
                cells += ["", "", ""]
        lines.append("\t".join(cells))
    atomic_write_text(path, "\n".join(lines) + "\n")


def read_trc(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TRC file.

    Returns
    -------
    dict with ``names`` (list of str), ``positions`` (F, J, 3) float (NaN = missing),
    ``frames`` (F,) int frame numbers, ``times`` (F,), ``fps`` float, ``units`` str.
    """
    try:
        with open(path, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise MocapInputError(f"cannot read TRC file {path}: {e.strerror}") from e
    try:
        head = lines[2].split("\t")
        keys = lines[1].split("\t")
        meta = dict(zip(keys, head))
        fps = float(meta.get("DataRate", meta.get("CameraRate")))
        units = meta.get("Units", "m").strip()
        n_markers = int(meta["NumMarkers"])
        names = [c.strip() for c in lines[3].split("\t")[2:] if c.strip()]
        if len(names) != n_markers:
            raise ValueError(f"{len(names)} marker names for NumMarkers={n_markers}")
        rows = []
        for ln in lines[5:]:
            if not ln.strip():
                continue
            cells = ln.split("\t")
            cells += [""] * (2 + 3 * n_markers - len(cells))
            rows.append([float(c) if c.strip() else np.nan for c in cells[: 2 + 3 * n_markers]])
        A = np.array(rows, dtype=float).reshape(len(rows), 2 + 3 * n_markers)
    except (IndexError, KeyError, ValueError) as e:
        raise MocapInputError(f"TRC file {path} does not parse: {e}") from e
    return {
        "names": names,
        "positions": A[:, 2:].reshape(len(rows), n_markers, 3),
        "frames": A[:, 0].astype(int),
        "times": A[:, 1],
        "fps": fps,
        "units": units,
    }
