"""From a spots table (docs/formats.md) to the solver's arrays, and back to poses.

Works on plain column arrays (the CLI reads and validates the file with
:mod:`antenna_metrology.io`); the numeric core stays free of file handling.

Each frame's rows become observation slots (detector, beam). A frame whose
rows cannot be used gets ``bad-input`` with the reason, never a silent drop:

* an unknown beam name;
* a spot with an empty beam on a lateral-effect detector (a centroid of
  several beams cannot be attributed);
* spots with unknown ids on an imaging detector are identified by assignment
  (Hungarian, scipy) to the spots predicted at a prior pose; a spot farther
  than the gate from every free prediction makes the frame ``bad-input``.

An unknown detector name is an error for the whole file (the configuration
does not match the data).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from ..errors import InputError, ShapeError
from .model import Layout

__all__ = ["SPOT_COLUMNS", "SpotFrames", "spots_to_frames"]

#: The columns of a spots table (docs/formats.md) that :func:`spots_to_frames` reads.
SPOT_COLUMNS = ("frame", "t_s", "detector", "beam", "u_mm", "v_mm")


@dataclass
class SpotFrames:
    """Frames of spots as arrays: the input of :func:`.solve.solve_poses`.

    Build it from a spots table's columns with :meth:`from_columns` (or
    :func:`spots_to_frames`); index it with a slice or an index array to take
    some frames (``frames[1000:2000]``).

    Attributes
    ----------
    frame : ndarray of int, shape (F,)
        Frame numbers, ascending.
    t_s : ndarray, shape (F,)
        Time of each frame (its first reading, s).
    slot_det, slot_beam : ndarray of int, shape (S,)
        Detector and beam index (into the layout's names) of each slot.
    uv_mm : ndarray, shape (F, S, 2)
        Measured spots ``(u, v)`` in each detector's frame (mm); NaN where not
        observed.
    bad : ndarray of bool, shape (F,)
        Frames whose rows cannot be used (``bad-input``).
    message : ndarray of str, shape (F,)
        Why a frame is bad (empty otherwise).
    """

    frame: NDArray[np.int64]
    t_s: NDArray[np.float64]
    slot_det: NDArray[np.int64]
    slot_beam: NDArray[np.int64]
    uv_mm: NDArray[np.float64]
    bad: NDArray[np.bool_]
    message: NDArray[np.object_]

    def __post_init__(self) -> None:
        n, s = len(self.frame), len(self.slot_det)
        if self.uv_mm.shape != (n, s, 2):
            raise ShapeError(
                f"SpotFrames.uv_mm: expected shape ({n}, {s}, 2), got {self.uv_mm.shape}"
            )
        for name in ("t_s", "bad", "message"):
            if np.shape(getattr(self, name)) != (n,):
                raise ShapeError(
                    f"SpotFrames.{name}: expected shape ({n},), got {np.shape(getattr(self, name))}"
                )

    @classmethod
    def from_columns(
        cls,
        layout: Layout,
        columns: Mapping[str, ArrayLike],
        *,
        prior_pose: ArrayLike | None = None,
        gate_mm: float = 1.0,
        source: str = "spots",
        first_row: int = 0,
    ) -> SpotFrames:
        """:func:`spots_to_frames` as a constructor (same parameters)."""
        return spots_to_frames(
            layout,
            columns,
            prior_pose=prior_pose,
            gate_mm=gate_mm,
            source=source,
            first_row=first_row,
        )

    def __len__(self) -> int:
        return len(self.frame)

    def __getitem__(self, index: int | slice | ArrayLike) -> SpotFrames:
        """The frames selected by an integer (a 1-frame SpotFrames), a slice,
        an index array or a boolean mask."""
        if isinstance(index, int | np.integer) and not isinstance(index, bool):
            n = len(self)
            if not -n <= int(index) < n:
                raise InputError(f"SpotFrames index {int(index)} out of range for {n} frames")
            index = slice(int(index) % n, int(index) % n + 1)
        if not isinstance(index, slice):
            index = np.asarray(index)
            if index.ndim != 1:
                raise ShapeError(f"SpotFrames index: expected 1-D, got shape {index.shape}")
        return SpotFrames(
            self.frame[index],
            self.t_s[index],
            self.slot_det,
            self.slot_beam,
            self.uv_mm[index],
            self.bad[index],
            self.message[index],
        )


class _Index(dict):
    """Name -> index, ``missing`` for an unknown name (a C-speed lookup per row)."""

    def __init__(self, names, missing: int, extra=None):
        super().__init__({n: i for i, n in enumerate(names)}, **(extra or {}))
        self.missing = missing

    def __missing__(self, key):
        return self.missing


def spots_to_frames(
    layout: Layout,
    columns: Mapping[str, ArrayLike],
    *,
    prior_pose: ArrayLike | None = None,
    gate_mm: float = 1.0,
    source: str = "spots",
    first_row: int = 0,
) -> SpotFrames:
    """Group spot rows into frames and slots.

    Parameters
    ----------
    layout : Layout
    columns : mapping of str to array_like, each shape (R,)
        ``frame, t_s, detector, beam, u_mm, v_mm`` (docs/formats.md, the output
        of :func:`.simulate.simulate_spots`); ``beam`` empty where unknown.
    prior_pose : array_like, shape (6,), optional
        Pose at which unknown beam ids are predicted (default nominal).
    gate_mm : float
        Largest distance between a spot and its assigned prediction.
    source : str
        Name used in error messages.
    first_row : int
        0-based row of the first of these rows in their file (a chunk's
        offset), for the row numbers of the messages.

    Returns
    -------
    SpotFrames

    Raises
    ------
    InputError
        A missing column, or a detector name that is not in the layout.
    ShapeError
        Columns of different lengths.
    """
    missing = [k for k in SPOT_COLUMNS if k not in columns]
    if missing:
        raise InputError(f"{source}: missing column(s) {missing}; expected {list(SPOT_COLUMNS)}")
    lengths = {k: np.shape(columns[k]) for k in SPOT_COLUMNS}
    if len(set(lengths.values())) != 1 or len(next(iter(lengths.values()))) != 1:
        raise ShapeError(f"{source}: expected columns of one length (R,), got {lengths}")
    frame = np.asarray(columns["frame"], dtype=np.int64)
    t = np.asarray(columns["t_s"], dtype=float)
    det = np.asarray(columns["detector"], dtype=object)
    beam = np.asarray(columns["beam"], dtype=object)
    u = np.asarray(columns["u_mm"], dtype=float)
    v = np.asarray(columns["v_mm"], dtype=float)
    det_idx = np.fromiter(
        map(_Index(layout.detector_names, -1).__getitem__, det), np.int64, det.size
    )
    if (det_idx < 0).any():
        i = int(np.flatnonzero(det_idx < 0)[0])
        raise InputError(
            f"{source}: row {first_row + i + 1}: detector {det[i]!r} is not in the "
            f"configuration (expected one of {list(layout.detector_names)})"
        )
    beam_idx = np.fromiter(
        map(_Index(layout.beam_names, -2, {"": -1}).__getitem__, beam), np.int64, beam.size
    )

    if frame.size and (np.diff(frame) >= 0).all():  # in frame order (a stream): no sort
        first = np.flatnonzero(np.r_[True, frame[1:] != frame[:-1]])
        frames = frame[first]
        inv = np.repeat(np.arange(first.size), np.diff(np.r_[first, frame.size]))
        # NaN-propagating minimum, as np.minimum.at below
        t_f = np.minimum.reduceat(t, first) if t.size else np.zeros(0)
    else:
        frames, inv = np.unique(frame, return_inverse=True)
        t_f = np.full(frames.size, np.inf)
        np.minimum.at(t_f, inv, t)
    n_f = frames.size
    bad = np.zeros(n_f, dtype=bool)
    message = np.full(n_f, "", dtype=object)
    for i in np.flatnonzero(beam_idx == -2):
        f = inv[i]
        if not bad[f]:
            bad[f] = True
            message[f] = f"unknown beam {beam[i]!r} on {det[i]}"
    unknown = beam_idx == -1
    lateral = unknown & ~layout.imaging[det_idx]
    for i in np.flatnonzero(lateral):
        f = inv[i]
        if not bad[f]:
            bad[f] = True
            message[f] = (
                f"spot without beam id on lateral-effect detector {det[i]} "
                "(a centroid of several beams cannot be attributed)"
            )
    # assignment of unknown ids on imaging detectors
    if np.any(unknown & ~lateral):
        pose0 = layout.body_nominal if prior_pose is None else np.asarray(prior_pose, float)
        sd_all, sb_all = layout.all_slots()
        pred, _, inside, _ = layout.predict(pose0, sd_all, sb_all)
        known_taken = {
            (int(inv[i]), int(det_idx[i]), int(beam_idx[i])) for i in np.flatnonzero(beam_idx >= 0)
        }
        rows = np.flatnonzero(unknown & ~lateral)
        for f in np.unique(inv[rows]):
            for d in np.unique(det_idx[rows][inv[rows] == f]):
                sel = rows[(inv[rows] == f) & (det_idx[rows] == d)]
                cand = np.flatnonzero((sd_all == d) & inside)
                cand = np.array(
                    [c for c in cand if (f, d, int(sb_all[c])) not in known_taken], dtype=np.int64
                )
                meas = np.column_stack([u[sel], v[sel]])
                if cand.size < sel.size or not np.isfinite(meas).all():
                    bad[f] = True
                    message[f] = f"cannot identify {sel.size} spots on {layout.detector_names[d]}"
                    continue
                cost = np.linalg.norm(meas[:, None] - pred[cand][None], axis=-1)
                ri, ci = linear_sum_assignment(cost)
                if np.any(cost[ri, ci] > gate_mm):
                    bad[f] = True
                    message[f] = (
                        f"a spot on {layout.detector_names[d]} is farther than "
                        f"{gate_mm} mm from every predicted spot"
                    )
                    continue
                beam_idx[sel[ri]] = sb_all[cand[ci]]
    use = beam_idx >= 0
    pairs = det_idx[use] * len(layout.beam_names) + beam_idx[use]
    slot_keys, slot_of = np.unique(pairs, return_inverse=True)
    slot_det = slot_keys // len(layout.beam_names)
    slot_beam = slot_keys % len(layout.beam_names)
    uv = np.full((n_f, slot_keys.size, 2), np.nan)
    uv[inv[use], slot_of, 0] = u[use]
    uv[inv[use], slot_of, 1] = v[use]
    return SpotFrames(frames, t_f, slot_det, slot_beam, uv, bad, message)
