"""The PSD paper's two set-ups, reproduced (docs/psd.md, tests/psd/test_validation.py).

* :func:`table2_case`: the simulation of Lin et al. 2022, Table 2 (exact spots).
* :func:`experiment_protocol`: the 41-position experiment of Sec. 8 with beams
  like Eq. 18-20: the PSD on an X-Z stage, the first 31 positions calibrate the
  beams (stage position + 2D spot = 3D point on the beam), the last 10 are
  solved and compared with the stage. The paper's figures of the stage path
  are missing; the path used here is stated in :data:`STAGE_PATH_NOTE`.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import example_text, parse_config
from ..errors import InputError
from ..frames import POSE_FIELDS, compose, pose_difference, transform_points
from ..psd import Bound, Layout, SpotFrames, crlb, fit_beams, simulate_spots, solve_poses
from ..results import Result

__all__ = [
    "STAGE_PATH_NOTE",
    "ExperimentResult",
    "MethodOutcome",
    "RunSummary",
    "Table2Result",
    "experiment_protocol",
    "stage_path",
    "table2_case",
]

TABLE2_DISPLACEMENT = np.array([1.0, 0.5, 1.5, 3.0, 2.0, 4.0])
STAGE_PATH_NOTE = (
    "41 stage positions: Z from -20 to +20 mm in 1 mm steps, X cycling through "
    "-2, -1, 0, 1, 2 mm; no rotation (the paper's Fig. 13 is missing)"
)


def _layout(name: str) -> Layout:
    return Layout.from_config(parse_config(tomllib.loads(example_text(name))).psd)


def _summary(err: np.ndarray) -> dict[str, float]:
    rms = np.sqrt(np.nanmean(err**2, axis=0))
    return {k: float(v) for k, v in zip(POSE_FIELDS, rms, strict=True)}


@dataclass
class MethodOutcome(Result):
    """One solver on the Table 2 spots.

    Attributes
    ----------
    pose : list of float, length 6
        The solved ``body2antenna`` (mm, deg).
    error : dict of str -> float
        ``pose_difference(truth, pose)`` by component (mm, deg).
    status : str
    alternatives : list of list of float
        The other solutions (each ``body2antenna``, mm, deg).
    """

    pose: list[float]
    error: dict[str, float]
    status: str
    alternatives: list[list[float]]


@dataclass
class Table2Result(Result):
    """:func:`table2_case`: every method on the exact spots of Lin et al. 2022, Table 2.

    Attributes
    ----------
    truth : list of float, length 6
        The true ``body2antenna`` (mm, deg).
    paper, rigid, ml : MethodOutcome
    crlb_1um : Bound
        The Cramer-Rao bound at the truth for 1 um spot noise.
    """

    truth: list[float]
    paper: MethodOutcome
    rigid: MethodOutcome
    ml: MethodOutcome
    crlb_1um: Bound

    def __getitem__(self, method: str) -> MethodOutcome:
        """The outcome of a method by name (``"paper"``, ``"rigid"``, ``"ml"``)."""
        if method not in ("paper", "rigid", "ml"):
            raise InputError(f"method: expected 'paper', 'rigid' or 'ml', got {method!r}")
        return getattr(self, method)


def table2_case() -> Table2Result:
    """Every method on the exact Table 2 spots; errors and alternatives.

    Returns
    -------
    Table2Result
    """
    lay = _layout("seed-psd-table2")
    truth = compose(lay.body_nominal, TABLE2_DISPLACEMENT)
    sd, sb = lay.all_slots()
    uv = lay.predict(truth, sd, sb)[0][None]
    out: dict[str, MethodOutcome] = {}
    for method in ("paper", "rigid", "ml"):
        res = solve_poses(lay, sd, sb, uv, method=method, start=truth)
        err = pose_difference(truth, res.body2antenna[0])
        out[method] = MethodOutcome(
            pose=res.body2antenna[0].tolist(),
            error={k: float(v) for k, v in zip(POSE_FIELDS, err, strict=True)},
            status=str(res.status[0]),
            alternatives=res.alternatives.get(0, np.zeros((0, 6))).tolist(),
        )
    return Table2Result(truth=truth.tolist(), crlb_1um=crlb(lay, truth, noise_um=1.0), **out)


def stage_path(n: int = 41) -> np.ndarray:
    """Stage displacements of the experiment protocol (:data:`STAGE_PATH_NOTE`).

    Parameters
    ----------
    n : int
        Positions.

    Returns
    -------
    ndarray, shape (n, 6)
        Displacements from the nominal pose (mm, deg).
    """
    k = np.arange(n)
    x = (k % 5) - 2.0
    z = -20.0 + 40.0 * k / max(n - 1, 1)
    return np.column_stack([x, np.zeros(n), z, np.zeros((n, 3))])


@dataclass
class RunSummary(Result):
    """One calibration / solver combination of the experiment.

    Attributes
    ----------
    rms : dict of str -> float
        RMS error per pose component over the evaluated frames (mm, deg).
    statuses : dict of str -> int
        Frames per status.
    """

    rms: dict[str, float]
    statuses: dict[str, int]


@dataclass
class ExperimentResult(Result):
    """:func:`experiment_protocol`: the Sec. 8 experiment, simulated.

    Attributes
    ----------
    stage_path : str
        How the stage moves (:data:`STAGE_PATH_NOTE`).
    noise_um : float
    repeats : int
    runs : dict of str -> RunSummary
        By ``"<lines>-lines/<solver>"``: ``paper``/``tls`` lines and the
        ``paper``, ``rigid``, ``ml`` and ``ml-no-rotation`` solvers.
    crlb : Bound
        The bound at the first evaluated position.

    ``as_dict()`` puts the runs at the top level, beside the other fields.
    """

    stage_path: str
    noise_um: float
    repeats: int
    runs: dict[str, RunSummary] = field(default_factory=dict)
    crlb: Bound | None = None

    def __getitem__(self, key: str) -> RunSummary:
        """A run by name, e.g. ``"tls-lines/ml"``."""
        try:
            return self.runs[key]
        except KeyError:
            raise InputError(f"no run {key!r}; expected one of {sorted(self.runs)}") from None

    def as_dict(self) -> dict[str, Any]:
        """JSON form: ``stage_path, noise_um, repeats``, every run by name, ``crlb``."""
        return {
            "stage_path": self.stage_path,
            "noise_um": self.noise_um,
            "repeats": self.repeats,
            **{k: v.as_dict() for k, v in self.runs.items()},
            "crlb": None if self.crlb is None else self.crlb.as_dict(),
        }


def experiment_protocol(
    *,
    noise_um: float = 1.0,
    seed: int = 0,
    n_fit: int = 31,
    n_eval: int = 10,
    repeats: int = 1,
) -> ExperimentResult:
    """Simulate the Sec. 8 experiment and evaluate every method.

    Parameters
    ----------
    noise_um : float
        Spot noise (um).
    seed : int
    n_fit, n_eval : int
        Positions that calibrate the beams, and that are solved.
    repeats : int
        Independent noise realisations.

    Returns
    -------
    ExperimentResult
        RMS errors per pose component over the evaluation positions (and
        repeats), per calibration method, with the statuses seen and the CRLB.
    """
    truth_lay = _layout("seed-psd-experiment")
    path = stage_path(n_fit + n_eval)
    poses = compose(truth_lay.body_nominal, path)
    results = ExperimentResult(stage_path=STAGE_PATH_NOTE, noise_um=noise_um, repeats=repeats)
    errs: dict[str, list[np.ndarray]] = {}
    statuses: dict[str, list[str]] = {}
    rng = np.random.default_rng(seed)
    for _ in range(repeats):
        cols = simulate_spots(
            truth_lay,
            poses,
            np.arange(len(poses)) * 0.1,
            noise_um=noise_um,
            seed=int(rng.integers(1 << 31)),
        )
        fd = SpotFrames.from_columns(truth_lay, cols)
        # calibration points: the stage's known position carries the 2D spot to 3D
        fit_f = fd.frame < n_fit
        body = truth_lay.spot_points_body(fd.slot_det, fd.uv_mm[fit_f])
        pts = transform_points(poses[fd.frame[fit_f]][:, None], body[:, :, None, :])[:, :, 0]
        names = np.array([truth_lay.beam_names[b] for b in fd.slot_beam], dtype=object)
        for calib in ("paper", "tls"):
            fits = fit_beams(np.tile(names, fit_f.sum()), pts.reshape(-1, 3), method=calib)
            lay = dataclasses.replace(
                truth_lay,
                origins_mm=np.array(
                    [
                        fits[b].emitter_point(5780.0)  # lasers 5.78 m away
                        for b in truth_lay.beam_names
                    ]
                ),
                directions=np.array([fits[b].direction for b in truth_lay.beam_names]),
            )
            ev = ~fit_f
            for method in ("paper", "rigid", "ml", "ml-no-rotation"):
                # the stage does not rotate: "ml-no-rotation" holds the three
                # angles at zero, the constrained solve for DOFs the layout
                # cannot see
                fixed = ("rx_deg", "ry_deg", "rz_deg") if method == "ml-no-rotation" else ()
                res = solve_poses(
                    lay,
                    fd[ev],
                    method="ml" if fixed else method,
                    fixed=fixed,
                    start=lay.body_nominal,
                    init="start" if fixed else "rigid",
                )
                key = f"{calib}-lines/{method}"
                errs.setdefault(key, []).append(
                    pose_difference(poses[fd.frame[ev]], res.body2antenna)
                )
                statuses.setdefault(key, []).extend(res.status.tolist())
    for key, e in errs.items():
        results.runs[key] = RunSummary(
            rms=_summary(np.concatenate(e)),
            statuses={s: statuses[key].count(s) for s in sorted(set(statuses[key]))},
        )
    results.crlb = crlb(truth_lay, poses[n_fit], noise_um=noise_um)
    return results
