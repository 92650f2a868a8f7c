"""The FBG chain against its forward model and against the paper (docs/fbg.md).

Every function takes an optional ``[fbg]`` section (default the bundled
``seed-fbg-lab``), compiles it with the chain's ``from_config`` constructors and
returns a typed result (:class:`~antenna_metrology.results.Result`, ``.as_dict()``
for JSON).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..config import example_text, parse_config
from ..fbg import (
    PlatformModel,
    SensorModel,
    StructureModel,
    simulate_readings,
    solve_platform,
    solve_readings,
    solve_structure,
)
from ..frames import POSE_FIELDS
from ..results import Result

if TYPE_CHECKING:
    from ..config.models import FbgSection

__all__ = [
    "PAPER_TABLE2",
    "MonteCarloPitch",
    "MonteCarloResult",
    "NoiseFreeCase",
    "NoiseFreeResult",
    "PaperTable2Case",
    "PaperTable2Result",
    "TemperatureCase",
    "WrongTemperatureResult",
    "monte_carlo",
    "noise_free",
    "paper_table2",
    "seed_fbg",
    "wrong_temperature",
]

#: Zhao et al. 2019, Table 2: strains at pitch 30 deg; rows are the sensors in
#: Table 1 order (L/5: -120, 0, 120; 4L/5: -120, 0, 120), columns legs 1-4.
PAPER_TABLE2 = np.array(
    [
        [0.000079, 0.000112, -0.000172, -0.000166],
        [0.000019, 0.000028, 0.000049, 0.000053],
        [-0.000272, -0.00019, 0.000132, 0.000107],
        [-0.000335, -0.000295, 0.000263, 0.000261],
        [-0.000024, -0.000015, 0.000001, -0.000046],
        [0.000429, 0.000327, -0.000395, -0.000289],
    ]
)
#: Zhao et al. 2019, Table 3 and 4: the iFEM's platform shift (mm) and rotation
#: (deg) at pitch 30 deg.
PAPER_TABLE3_IFEM_30DEG_MM = (0.03, -0.59, 0.0)
PAPER_TABLE4_IFEM_30DEG_DEG = (1.619, -0.013, 0.0)


def _pose_dict(v: ArrayLike) -> dict[str, float]:
    return {k: float(x) for k, x in zip(POSE_FIELDS, np.asarray(v, float), strict=True)}


def seed_fbg(*, redundant: bool = True) -> FbgSection:
    """The bundled ``seed-fbg-lab`` example's ``[fbg]`` section.

    Parameters
    ----------
    redundant : bool
        Keep the two redundant gratings per leg (``-g``, ``-h``); False gives the
        paper's Table 1 layout of six per leg (no redundancy).

    Returns
    -------
    FbgSection
    """
    fbg = parse_config(tomllib.loads(example_text("seed-fbg-lab"))).fbg
    if redundant:
        return fbg
    return fbg.model_copy(
        update={"sensors": [s for s in fbg.sensors if s.name[-2:] not in ("-g", "-h")]}
    )


# --------------------------------------------------------------------------- noise-free


@dataclass
class NoiseFreeCase(Result):
    """One strain model's errors against the forward model.

    Attributes
    ----------
    max_end_error_mm : float
        Largest end-node shift error over legs, axes and pitches (mm).
    relative_to_largest : float
        The same over the largest true end-node shift component.
    max_displacement_error : dict of str to float
        Largest error of each ``platform_displacement`` component (mm, deg).
    """

    max_end_error_mm: float
    relative_to_largest: float
    max_displacement_error: dict[str, float]


@dataclass
class NoiseFreeResult(Result):
    """:func:`noise_free`.

    Attributes
    ----------
    pitch_deg : list of float
    largest_end_shift_mm : float
    end_load_model : NoiseFreeCase
        The end-load strain model alone (Eq. 11-13).
    with_self_weight : NoiseFreeCase
        With the legs' self-weight term (pitch known).
    truth_platform_displacement : ndarray, shape (A, 6)
    truth_mean_end_shift_mm : ndarray, shape (A, 3)
    """

    pitch_deg: list[float]
    largest_end_shift_mm: float
    end_load_model: NoiseFreeCase
    with_self_weight: NoiseFreeCase
    truth_platform_displacement: np.ndarray
    truth_mean_end_shift_mm: np.ndarray


def noise_free(
    fbg: FbgSection | None = None, pitch_deg: ArrayLike = (15, 30, 45, 60, 75, 90)
) -> NoiseFreeResult:
    """Exact strains from the forward model through the iFEM: end-node and pose errors.

    Parameters
    ----------
    fbg : FbgSection, optional
        Default :func:`seed_fbg`.
    pitch_deg : array_like, shape (A,)

    Returns
    -------
    NoiseFreeResult
    """
    fbg = seed_fbg(redundant=False) if fbg is None else fbg
    structure = StructureModel.from_config(fbg)
    pitch = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    truth = solve_structure(structure, pitch)
    model = structure.platform
    largest = float(np.abs(truth.end_shift_mm).max())
    cases = []
    for g in (None, model.gravity_change(pitch)):
        r = solve_platform(model, truth.strain, g)
        err = float(np.abs(r.end_shift_mm - truth.end_shift_mm).max())
        perr = np.abs(r.platform_displacement - truth.platform_displacement).max(0)
        cases.append(NoiseFreeCase(err, err / largest, _pose_dict(perr)))
    return NoiseFreeResult(
        pitch.tolist(),
        largest,
        cases[0],
        cases[1],
        truth.platform_displacement,
        truth.mean_end_shift_mm,
    )


# --------------------------------------------------------------------------- Monte Carlo


@dataclass
class MonteCarloPitch(Result):
    """Error statistics at one pitch angle (``repeats`` noisy samples).

    Attributes
    ----------
    pitch_deg : float
    truth_mean_end_shift_mm : ndarray, shape (3,)
    mean_end_shift_error_mean_mm, mean_end_shift_error_std_mm : ndarray, shape (3,)
        Mean and standard deviation of the Eq. 18 shift's error (mm).
    displacement_error_mean, displacement_error_std : dict of str to float
        The same for ``platform_displacement`` (mm, deg).
    """

    pitch_deg: float
    truth_mean_end_shift_mm: np.ndarray
    mean_end_shift_error_mean_mm: np.ndarray
    mean_end_shift_error_std_mm: np.ndarray
    displacement_error_mean: dict[str, float]
    displacement_error_std: dict[str, float]


@dataclass
class MonteCarloResult(Result):
    """:func:`monte_carlo`.

    Attributes
    ----------
    wavelength_noise_pm, temperature_noise_k : float
    repeats : int
    peak_strain_microstrain : float
    per_pitch : list of MonteCarloPitch
    """

    wavelength_noise_pm: float
    temperature_noise_k: float
    repeats: int
    peak_strain_microstrain: float
    per_pitch: list[MonteCarloPitch]

    def at(self, pitch_deg: float) -> MonteCarloPitch:
        """The row of one pitch angle; ``InputError`` if it was not simulated."""
        from ..errors import InputError

        for row in self.per_pitch:
            if row.pitch_deg == float(pitch_deg):
                return row
        raise InputError(
            f"pitch {pitch_deg} deg: expected one of {[r.pitch_deg for r in self.per_pitch]}"
        )


def monte_carlo(
    fbg: FbgSection | None = None,
    pitch_deg: ArrayLike = (30, 45, 60),
    *,
    wavelength_noise_pm: float = 1.0,
    temperature_noise_k: float = 0.1,
    repeats: int = 500,
    seed: int = 0,
) -> MonteCarloResult:
    """Noisy readings -> strains -> platform: error statistics per pitch angle.

    Parameters
    ----------
    fbg : FbgSection, optional
    pitch_deg : array_like, shape (A,)
    wavelength_noise_pm, temperature_noise_k : float
        Read-out noise (pm, K), Gaussian.
    repeats : int
        Samples per pitch.
    seed : int

    Returns
    -------
    MonteCarloResult
    """
    fbg = seed_fbg(redundant=False) if fbg is None else fbg
    structure = StructureModel.from_config(fbg)
    sensors = SensorModel.from_config(fbg)
    model = structure.platform
    pitch = np.atleast_1d(np.asarray(pitch_deg, dtype=float))
    sim = simulate_readings(
        structure,
        sensors,
        pitch,
        wavelength_noise_pm=wavelength_noise_pm,
        temperature_noise_k=temperature_noise_k,
        repeats=repeats,
        seed=seed,
    )
    r = solve_readings(sensors, model, sim.wavelengths, sim.temperatures, sim.elevations)
    truth_pose = np.repeat(sim.truth.platform_displacement, repeats, axis=0)
    truth_shift = np.repeat(sim.truth.mean_end_shift_mm, repeats, axis=0)
    rows = []
    for a, p in enumerate(pitch):
        sl = slice(a * repeats, (a + 1) * repeats)
        e_pose = r.platform_displacement[sl] - truth_pose[sl]
        e_shift = r.mean_end_shift_mm[sl] - truth_shift[sl]
        rows.append(
            MonteCarloPitch(
                float(p),
                sim.truth.mean_end_shift_mm[a],
                e_shift.mean(0),
                e_shift.std(0),
                _pose_dict(e_pose.mean(0)),
                _pose_dict(e_pose.std(0)),
            )
        )
    return MonteCarloResult(
        float(wavelength_noise_pm),
        float(temperature_noise_k),
        int(repeats),
        float(np.abs(sim.truth.strain).max() * 1e6),
        rows,
    )


# --------------------------------------------------------------------------- temperature


@dataclass
class TemperatureCase(Result):
    """The platform's apparent motion from a temperature error.

    Attributes
    ----------
    mean_end_shift_mm : ndarray, shape (3,)
    platform_displacement : dict of str to float
        (mm, deg).
    """

    mean_end_shift_mm: np.ndarray
    platform_displacement: dict[str, float]


@dataclass
class WrongTemperatureResult(Result):
    """:func:`wrong_temperature`.

    Attributes
    ----------
    error_k : float
    strain_error_per_k_microstrain : float
        ``xi / (1 - p_e)`` in microstrain per K (Eq. 19).
    all_legs, leg1_only : TemperatureCase
    """

    error_k: float
    strain_error_per_k_microstrain: float
    all_legs: TemperatureCase
    leg1_only: TemperatureCase


def wrong_temperature(
    fbg: FbgSection | None = None, error_k: float = 1.0
) -> WrongTemperatureResult:
    """Platform error when the legs' temperature is off by ``error_k``.

    On all legs, then on the first leg only; propagated through the linear
    chain exactly (a temperature read ``error_k`` too high removes
    ``xi error_k / (1 - p_e)`` from every compensated strain).

    Parameters
    ----------
    fbg : FbgSection, optional
    error_k : float
        Temperature error (K).

    Returns
    -------
    WrongTemperatureResult
    """
    fbg = seed_fbg(redundant=False) if fbg is None else fbg
    model = PlatformModel.from_config(fbg)
    per_k = SensorModel.from_config(fbg).strain_per_k
    cases = []
    for legs in (list(range(len(model.legs))), [0]):
        eps = np.zeros((1, len(model.sensor_names)))
        for j in legs:
            eps[0, model.sensor_leg == j] = -per_k * error_k
        r = solve_platform(model, eps)
        cases.append(
            TemperatureCase(r.mean_end_shift_mm[0], _pose_dict(r.platform_displacement[0]))
        )
    return WrongTemperatureResult(float(error_k), per_k * 1e6, cases[0], cases[1])


# --------------------------------------------------------------------------- Table 2


@dataclass
class PaperTable2Case(Result):
    """The paper's Table 2 strains through one reading of its sensor layout.

    Attributes
    ----------
    condition : list of float
        Each leg's condition number (inf -> None in JSON).
    mean_end_shift_mm : ndarray, shape (3,)
    platform_displacement : dict of str to float
    end_shift_mm : ndarray, shape (J, 3)
    """

    condition: list[float]
    mean_end_shift_mm: np.ndarray
    platform_displacement: dict[str, float]
    end_shift_mm: np.ndarray


@dataclass
class PaperTable2Result(Result):
    """:func:`paper_table2`.

    Attributes
    ----------
    paper_table3_ifem_30deg_mm, paper_table4_ifem_30deg_deg : tuple of float
        The paper's iFEM shift (mm) and rotation (deg) at 30 deg.
    table1_placement : PaperTable2Case
        Table 1's layout (L/5 sensor 2 at beta 0).
    table2_labels : PaperTable2Case
        The layout as Table 2's rows label it (beta 45).
    """

    paper_table3_ifem_30deg_mm: tuple[float, float, float]
    paper_table4_ifem_30deg_deg: tuple[float, float, float]
    table1_placement: PaperTable2Case
    table2_labels: PaperTable2Case


def paper_table2(fbg: FbgSection | None = None) -> PaperTable2Result:
    """The paper's Table 2 strains (pitch 30 deg) through our model, twice.

    With the Table 1 placement (L/5 sensor 2 at beta 0) and as Table 2's rows
    label it (beta 45).

    Parameters
    ----------
    fbg : FbgSection, optional
        Must have four legs of six sensors in Table 1 order.

    Returns
    -------
    PaperTable2Result
    """
    fbg = seed_fbg(redundant=False) if fbg is None else fbg
    cases = []
    for beta in (0.0, 45.0):
        sensors = [
            s.model_copy(update={"beta_deg": beta}) if s.name.endswith("-b") else s
            for s in fbg.sensors
        ]
        model = PlatformModel.from_config(fbg.model_copy(update={"sensors": sensors}))
        eps = np.zeros((1, len(model.sensor_names)))
        for j in range(PAPER_TABLE2.shape[1]):
            eps[0, model.sensor_leg == j] = PAPER_TABLE2[:, j]
        r = solve_platform(model, eps)
        cases.append(
            PaperTable2Case(
                [leg.condition() for leg in model.legs],
                r.mean_end_shift_mm[0],
                _pose_dict(r.platform_displacement[0]),
                r.end_shift_mm[0],
            )
        )
    return PaperTable2Result(
        PAPER_TABLE3_IFEM_30DEG_MM, PAPER_TABLE4_IFEM_30DEG_DEG, cases[0], cases[1]
    )
