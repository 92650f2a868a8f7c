"""Contact chain: FBG strain sensors and inverse-FEM shape sensing of the legs.

Zhao et al. 2019 (``shared/seeds/001_*``; docs/fbg.md). A notebook session::

    import antenna_metrology as am
    cfg = am.load_example("seed-fbg-lab")
    structure = am.fbg.StructureModel.from_config(cfg.fbg)   # forward model (twin)
    sensors = am.fbg.SensorModel.from_config(cfg.fbg)        # wavelength -> strain
    platform = am.fbg.PlatformModel.from_config(cfg.fbg)     # strain -> legs -> platform
    sim = am.fbg.simulate_readings(structure, sensors, [0, 30, 60], wavelength_noise_pm=1)
    res = am.fbg.solve_readings(sensors, platform, sim.wavelengths, sim.temperatures,
                                sim.elevations)
    res.platform_displacement - sim.truth.platform_displacement

Modules: wavelength to strain (``sensors``, Eq. 16, 19), inverse frame elements
(``ifem``, Eq. 1-7), surface-to-section strain maps and the legs (``model``,
Eq. 8, 11-15), the platform solve (``solve``, Eq. 18, A1), placement
(``placement``, Sec. 2.3), gravity (``gravity``), the PyNite forward model
(``forward``, needs the ``fem`` extra) and the twin's readings (``simulate``).
The configuration is read only by the ``from_config`` constructors.
"""

from .forward import ForwardResult, StructureModel, solve_structure, surface_strain_exact
from .gravity import STANDARD_GRAVITY_M_S2, gravity_change, gravity_vector
from .ifem import ElementKind, b_matrix, leg_operator
from .model import (
    COND_UNOBSERVABLE,
    STRAIN_MODELS,
    LegGeometry,
    LegModel,
    PlatformModel,
    StrainModel,
    end_load_basis,
    leg_frame,
    surface_row,
)
from .placement import (
    SINGULAR_CONDITION,
    LegPlacement,
    PlacementReport,
    PlacementSummary,
    placement,
    propose,
    redundancy_warnings,
    report,
)
from .sensors import (
    STRAIN_STATUSES,
    USABLE_STATUSES,
    SensorModel,
    StrainChannel,
    StrainSamples,
    TemperatureChannel,
    screen_series,
    strain_unit_hint,
    strains_from_wavelengths,
    temperature_histories,
    temperature_of,
    temperature_unit_hint,
    wavelength_unit_hint,
)
from .simulate import FbgSimulation, simulate_readings, thermal_truth
from .solve import (
    IDENTIFY_MARGIN_CHI2,
    LEG_STATUSES,
    PLATFORM_STATUSES,
    LegDeflection,
    NoisePropagation,
    PlatformResult,
    elevation_plausibility,
    leg_deflection,
    pivot_strains,
    propagate_noise,
    solve_platform,
    solve_readings,
    solve_strain_table,
)
from .stream import PlatformStream, StrainStream

__all__ = [
    "COND_UNOBSERVABLE",
    "IDENTIFY_MARGIN_CHI2",
    "LEG_STATUSES",
    "PLATFORM_STATUSES",
    "SINGULAR_CONDITION",
    "STANDARD_GRAVITY_M_S2",
    "STRAIN_MODELS",
    "STRAIN_STATUSES",
    "USABLE_STATUSES",
    "ElementKind",
    "FbgSimulation",
    "ForwardResult",
    "LegDeflection",
    "LegGeometry",
    "LegModel",
    "LegPlacement",
    "NoisePropagation",
    "PlacementReport",
    "PlacementSummary",
    "PlatformModel",
    "PlatformResult",
    "PlatformStream",
    "SensorModel",
    "StrainChannel",
    "StrainModel",
    "StrainSamples",
    "StrainStream",
    "StructureModel",
    "TemperatureChannel",
    "b_matrix",
    "elevation_plausibility",
    "end_load_basis",
    "gravity_change",
    "gravity_vector",
    "leg_deflection",
    "leg_frame",
    "leg_operator",
    "pivot_strains",
    "placement",
    "propagate_noise",
    "propose",
    "redundancy_warnings",
    "report",
    "screen_series",
    "simulate_readings",
    "solve_platform",
    "solve_readings",
    "solve_strain_table",
    "solve_structure",
    "strain_unit_hint",
    "strains_from_wavelengths",
    "surface_row",
    "surface_strain_exact",
    "temperature_histories",
    "temperature_of",
    "temperature_unit_hint",
    "thermal_truth",
    "wavelength_unit_hint",
]


def __dir__() -> list[str]:
    """The public namespace only (``__all__`` and the submodules)."""
    return sorted(
        [
            *__all__,
            "forward",
            "gravity",
            "ifem",
            "model",
            "placement",
            "sensors",
            "simulate",
            "solve",
        ]
    )
