"""Batch processing: a long run of frames solved chunk by chunk (CLI, service).

:class:`PoseProcessor` holds the solver options once and solves one chunk of
:class:`.data.SpotFrames` per :meth:`~PoseProcessor.process` call;
:meth:`~PoseProcessor.process_all` cuts a whole run into chunks and joins the
results with :meth:`.solve.PoseResult.concatenate`. Chunking bounds the memory
(the solver's arrays grow with frames x slots x candidates) and is invisible in
the result: every frame is solved independently, so the chunked result is
identical to a whole-run solve (tests/psd/test_batch.py).

With ``init="track"`` (the CLI's default) each frame starts from the previous
frame's accepted pose; the processor carries the last accepted pose and its
frame number from chunk to chunk, so the chunked result is again identical to
a whole-run solve. :meth:`~PoseProcessor.state` returns that carried state (a
small JSON-serialisable dict) and ``PoseProcessor(..., state=...)`` resumes
from it: "process half, store the state, a new processor from it, process the
rest" gives the result of one processor over everything.

With ``carry_start=True`` (monitoring) each chunk starts from the last good
pose of the previous one instead of the fixed ``start``: the search range then
follows a subreflector that drifts. That changes the reference pose, so it is
not a whole-run solve (which has one).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from .data import SpotFrames
from .model import Layout
from .solve import INITS, METHODS, PoseResult, _fit_warnings, _solve_poses

__all__ = ["PoseProcessor", "RunSummary", "solve_chunked"]

#: statuses whose pose can seed the next chunk
_GOOD = ("ok", "ambiguous")


class PoseProcessor:
    """Solve frames chunk by chunk with fixed options (see :func:`.solve.solve_poses`).

    Parameters
    ----------
    layout : Layout
    method : {"ml", "rigid", "paper"}
    init : {"rigid", "start", "track"}
        As in :func:`.solve.solve_poses`; ``"track"`` carries the tracked pose
        from chunk to chunk.
    start : array_like, shape (6,), optional
        Reference / starting pose ``body2antenna`` (mm, deg); default nominal.
    fixed : sequence of str, or array_like of bool, shape (6,)
        Pose components held exactly at the start value (names or a mask).
    prior_mean, prior_sigma : array_like, shape (6,), optional
        Gaussian prior (mm, deg).
    search_range : (float, float)
        (mm, deg) around the start.
    max_iter : int
    propagate_sigma : bool
        ``rigid`` / ``paper``: their own covariance by propagation (slow), or none.
    carry_start : bool
        Start each chunk from the last ``ok``/``ambiguous`` pose of the previous
        chunk (monitoring); default False (every chunk from ``start``).
    p_value_min : float, optional
        Fit test threshold (default the layout's ``poor_fit_p_value``).
    max_rejected : int
        Spots the robust re-solve may drop per frame.
    state : dict, optional
        A :meth:`state` of an earlier processor with the same options: resume
        after its last frame.

    Attributes
    ----------
    start : ndarray, shape (6,) or None
        The start the next chunk uses (None: nominal).
    track_from : (ndarray of shape (6,), int) or None
        ``init="track"``: the last accepted pose (mm, deg) and its frame number.
    """

    def __init__(
        self,
        layout: Layout,
        *,
        method: Literal["ml", "rigid", "paper"] = "ml",
        init: Literal["rigid", "start", "track"] = "rigid",
        start: ArrayLike | None = None,
        fixed: Sequence[str] = (),
        prior_mean: ArrayLike | None = None,
        prior_sigma: ArrayLike | None = None,
        search_range: tuple[float, float] = (50.0, 10.0),
        max_iter: int = 50,
        propagate_sigma: bool = True,
        carry_start: bool = False,
        p_value_min: float | None = None,
        max_rejected: int = 2,
        state: dict[str, Any] | None = None,
    ) -> None:
        if method not in METHODS:
            raise InputError(f"method: expected one of {list(METHODS)}, got {method!r}")
        if init not in INITS:
            raise InputError(f"init: expected one of {list(INITS)}, got {init!r}")
        self.layout = layout
        self.start = None if start is None else np.asarray(start, dtype=float)
        self.carry_start = carry_start
        self.track_from: tuple[np.ndarray, int] | None = None
        self.frames_done = 0
        self._options: dict[str, Any] = {
            "method": method,
            "init": init,
            "fixed": tuple(bool(f) if isinstance(f, bool | np.bool_) else f for f in fixed),
            "prior_mean": prior_mean,
            "prior_sigma": prior_sigma,
            "search_range": search_range,
            "max_iter": max_iter,
            "propagate_sigma": propagate_sigma,
            "p_value_min": p_value_min,
            "max_rejected": max_rejected,
        }
        if state is not None:
            self._resume(state)

    def state(self) -> dict[str, Any]:
        """What the next chunk depends on, as a small JSON-serialisable dict.

        Returns
        -------
        dict
            ``version`` (1), ``frames_done`` (frames processed so far),
            ``track_pose`` (the last accepted pose, 6 numbers in mm and deg, or
            None) and ``track_frame`` (its frame number, or None) of
            ``init="track"``, and ``start`` (the start of the next chunk, or
            None for nominal; changes with ``carry_start``).
        """
        pose, frame = self.track_from if self.track_from is not None else (None, None)
        return {
            "version": 1,
            "frames_done": int(self.frames_done),
            "track_pose": None if pose is None else [float(v) for v in pose],
            "track_frame": None if frame is None else int(frame),
            "start": None if self.start is None else [float(v) for v in self.start],
        }

    def _resume(self, state: dict[str, Any]) -> None:
        try:
            if state.get("version") != 1:
                raise ValueError(f"version {state.get('version')!r}, expected 1")
            pose, frame = state["track_pose"], state["track_frame"]
            if (pose is None) != (frame is None):
                raise ValueError("track_pose and track_frame go together")
            if pose is not None:
                arr = np.asarray(pose, dtype=float)
                if arr.shape != (6,) or not np.isfinite(arr).all():
                    raise ValueError(f"track_pose: expected 6 finite numbers, got {pose!r}")
                self.track_from = (arr, int(frame))
            if state["start"] is not None:
                start = np.asarray(state["start"], dtype=float)
                if start.shape != (6,) or not np.isfinite(start).all():
                    raise ValueError(f"start: expected 6 finite numbers, got {state['start']!r}")
                self.start = start
            self.frames_done = int(state["frames_done"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(f"PoseProcessor state: {exc}") from None

    def process(self, frames: SpotFrames) -> PoseResult:
        """Solve one chunk of frames.

        Parameters
        ----------
        frames : SpotFrames
            F frames.

        Returns
        -------
        PoseResult
            F frames, with the frames' numbers, times and bad-input messages.
        """
        res, track_from, _ = _solve_poses(
            self.layout,
            frames,
            start=self.start,
            bad_input=None,
            track_from=self.track_from,
            **self._options,
        )
        if self._options["init"] == "track":
            self.track_from = track_from
        self.frames_done += len(frames)
        if self.carry_start:
            good = np.flatnonzero(np.isin(res.status, _GOOD))
            if good.size:
                self.start = res.body2antenna[good[-1]].copy()
        return res

    def process_all(
        self,
        frames: SpotFrames,
        chunk_frames: int = 5000,
        progress: Callable[[Iterable[int], str], Iterable[int]] | None = None,
    ) -> PoseResult:
        """Solve a whole run in chunks of ``chunk_frames`` and join the results.

        Parameters
        ----------
        frames : SpotFrames
        chunk_frames : int
            Frames per :meth:`process` call (>= 1).
        progress : callable, optional
            ``progress(iterable, label)`` wrapping the chunk loop (a progress bar).

        Returns
        -------
        PoseResult
            All frames, in order.
        """
        if (
            isinstance(chunk_frames, bool)
            or not isinstance(chunk_frames, int | np.integer)
            or chunk_frames < 1
        ):
            raise InputError(f"chunk_frames: expected an integer >= 1, got {chunk_frames!r}")
        n = len(frames)
        if n == 0:
            return self.process(frames)
        starts: Iterable[int] = range(0, n, chunk_frames)
        if progress is not None:
            starts = progress(starts, "solving")
        parts = [self.process(frames[s : s + chunk_frames]) for s in starts]
        return PoseResult.concatenate(parts)


def solve_chunked(
    layout: Layout,
    frames: SpotFrames,
    *,
    chunk_frames: int = 5000,
    progress: Callable[[Iterable[int], str], Iterable[int]] | None = None,
    **options: Any,
) -> PoseResult:
    """:func:`.solve.solve_poses` on a long run, ``chunk_frames`` frames at a time.

    Parameters
    ----------
    layout : Layout
    frames : SpotFrames
    chunk_frames : int
    progress : callable, optional
        ``progress(iterable, label)``.
    **options
        :class:`PoseProcessor` options (``method``, ``init``, ``fixed``, ...).

    Returns
    -------
    PoseResult
        Identical to ``solve_poses(layout, frames, **options)`` (for
        ``init="track"`` too: the tracked pose is carried across chunks).
    """
    return PoseProcessor(layout, **options).process_all(frames, chunk_frames, progress)


class RunSummary:
    """:meth:`.solve.PoseResult.as_dict` of a whole run, built chunk by chunk.

    Keeps per frame only chi^2, degrees of freedom and the rejected spots (for
    :meth:`~.solve.PoseResult.fit_warnings`: 24 bytes a frame), the messages of
    frames that have one, and the first ``max_poses + 1`` frames' results
    (their ``poses`` list); so the summary of a long run costs little memory,
    and :meth:`as_dict` equals the whole run's ``as_dict()``.

    Parameters
    ----------
    max_poses : int
        As :meth:`.solve.PoseResult.as_dict`.
    """

    def __init__(self, max_poses: int = 100) -> None:
        self.max_poses = int(max_poses)
        self.frames = 0
        self.method: str | None = None
        self.sigma_source: str | None = None
        self._counts: dict[str, int] = {}
        self._alternatives: dict[int, list] = {}
        self._problems: dict[int, str] = {}
        self._rejected: dict[int, str] = {}
        self._chi2: list[np.ndarray] = []
        self._dof: list[np.ndarray] = []
        self._rej: list[np.ndarray] = []
        self._head: list[PoseResult] | None = []

    def add(self, res: PoseResult) -> None:
        """Take one chunk's result (chunks in order).

        Parameters
        ----------
        res : PoseResult
        """
        if len(res) == 0:
            return
        self.frames += len(res)
        self.method = res.method
        self.sigma_source = res.sigma_source
        for k, v in res.status_counts().items():
            self._counts[k] = self._counts.get(k, 0) + v
        for f, a in res.alternatives.items():
            self._alternatives[int(res.frame[f])] = np.asarray(a).tolist()
        for i in np.flatnonzero(res.message != ""):
            self._problems[int(res.frame[i])] = str(res.message[i])
        for i in np.flatnonzero(res.rejected != ""):
            self._rejected[int(res.frame[i])] = str(res.rejected[i])
        self._chi2.append(np.asarray(res.chi2, dtype=float))
        self._dof.append(np.asarray(res.dof))
        self._rej.append(np.asarray(res.rejected, dtype=object))
        if self._head is not None:
            self._head.append(res)
            if self.frames > self.max_poses:
                self._head = None

    def as_dict(self) -> dict[str, Any]:
        """The run's summary, as :meth:`.solve.PoseResult.as_dict` of all frames.

        Returns
        -------
        dict
        """
        if self._head:
            return PoseResult.concatenate(self._head).as_dict(self.max_poses)
        cat = lambda a, dt: np.concatenate(a) if a else np.zeros(0, dt)  # noqa: E731
        return {
            "frames": self.frames,
            "method": self.method,
            "sigma_source": self.sigma_source,
            "statuses": {k: self._counts[k] for k in sorted(self._counts)},
            "warnings": _fit_warnings(
                cat(self._chi2, float), cat(self._dof, np.int64), cat(self._rej, object)
            ),
            "alternatives": dict(self._alternatives),
            "problems": dict(self._problems),
            "rejected": dict(self._rejected),
        }
