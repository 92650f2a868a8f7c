"""The data formats of docs/formats.md, as table schemas.

Long format, one observation per row, units in the column names. Each schema
states which cells may be NaN (a reading that was lost is NaN, never a made-up
number) and which columns form the unique key.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import DataFormatError, InputError
from ..frames import POSE_FIELDS
from .tables import Column, TableSchema

__all__ = [
    "ACTUATORS",
    "BEAM_CALIBRATION",
    "ELEVATIONS",
    "ENCODER_LOG",
    "FBG_WAVELENGTHS",
    "LEG_DISPLACEMENTS",
    "PITCHES",
    "POSES",
    "POSE_STATUSES",
    "SCHEMAS",
    "SPOTS",
    "STRAINS",
    "TEMPERATURES",
    "fbg_strains_wide_schema",
    "fbg_wide_schema",
    "is_wide",
    "read_header",
    "schema_for",
    "temperatures_wide_schema",
    "wide_names",
]

#: Statuses a pose row may carry (the chains' per-frame outcomes).
POSE_STATUSES: tuple[str, ...] = (
    "ok",
    "ambiguous",
    "underdetermined",
    "outside",
    "bad-input",
    "poor-fit",
    "unobservable",
    "out-of-range",
    "degraded",
    "implausible",
)

_T = Column("t_s", "float", description="time, seconds (any epoch, stated by the producer)")
_FRAME = Column("frame", "int", minimum=0, description="frame number, >= 0")


def _spot_lost_whole(cols: Mapping[str, np.ndarray]):
    """A lost spot is lost whole: ``u_mm`` and ``v_mm`` are both NaN or both numbers."""
    bad = np.isnan(cols["u_mm"]) != np.isnan(cols["v_mm"])
    if bad.any():
        i = int(np.argmax(bad))
        col = "u_mm" if np.isnan(cols["u_mm"][i]) else "v_mm"
        return bad, col, "NaN in one of u_mm, v_mm only (a lost spot has both NaN)"
    return None


SPOTS = TableSchema(
    "spots",
    (
        _FRAME,
        _T,
        Column("detector", "str", description="detector name from the configuration"),
        Column("beam", "str", nullable=True, description="beam name; empty when unknown"),
        Column("u_mm", "float", nullable=True, description="spot along detector x; NaN: lost"),
        Column("v_mm", "float", nullable=True, description="spot along detector y; NaN: lost"),
    ),
    key=("frame", "detector", "beam"),
    key_requires_nonempty="beam",
    checks=(_spot_lost_whole,),
)

BEAM_CALIBRATION = TableSchema(
    "beam calibration",
    (
        Column("beam", "str"),
        Column("x_mm", "float"),
        Column("y_mm", "float"),
        Column("z_mm", "float"),
    ),
)


def _pose_values_need_status(cols: Mapping[str, np.ndarray]):
    """A pose row with status ``ok`` must carry all six numbers."""
    ok = cols["status"] == "ok"
    for name in POSE_FIELDS:
        bad = ok & np.isnan(cols[name])
        if bad.any():
            return bad, name, "NaN in a pose with status 'ok' (a pose that failed must say so)"
    return None


POSES = TableSchema(
    "poses",
    (
        _FRAME,
        _T,
        *(Column(n, "float", nullable=True) for n in POSE_FIELDS),
        Column("status", "str", choices=POSE_STATUSES),
        Column(
            "chi2",
            "float",
            required=False,
            nullable=True,
            minimum=0.0,
            description="sum of squared whitened residuals at the pose (PSD)",
        ),
        Column(
            "dof",
            "int",
            required=False,
            minimum=0,
            description="degrees of freedom of chi2 (0: exactly determined, no fit test)",
        ),
        Column(
            "p_value",
            "float",
            required=False,
            nullable=True,
            minimum=0.0,
            description="P(chi2_dof >= chi2); below the threshold the status is poor-fit",
        ),
        Column(
            "rejected",
            "str",
            required=False,
            nullable=True,
            description="spots dropped by the robust re-solve, detector/beam joined by ;",
        ),
    ),
    key=("frame",),
    extra=(
        (
            "s(" + "|".join(POSE_FIELDS) + ")",
            Column(
                "s",
                "float",
                nullable=True,
                minimum=0.0,
                description="one-sigma of that pose component",
            ),
        ),
        (
            "s?mean_end_shift_(x|y|z)_mm",
            Column(
                "mean_end_shift",
                "float",
                nullable=True,
                description="FBG: the Eq. 18 mean end-node shift (mm) or its one-sigma (s...)",
            ),
        ),
    ),
    checks=(_pose_values_need_status,),
)

FBG_WAVELENGTHS = TableSchema(
    "FBG wavelengths",
    (
        _T,
        Column("sensor", "str"),
        Column(
            "wavelength_nm",
            "float",
            nullable=True,
            minimum=0.0,
            minimum_exclusive=True,
            description="Bragg peak, > 0; NaN: peak lost",
        ),
    ),
    key=("t_s", "sensor"),
)

TEMPERATURES = TableSchema(
    "temperatures",
    (
        _T,
        Column("sensor", "str"),
        Column("temperature_c", "float", nullable=True, minimum=-273.15),
    ),
    key=("t_s", "sensor"),
)

# Encoder logs carry the raw hardware counters: integers, never NaN. Which of
# the four channels must be present depends on the configuration, so each is
# optional here; time order and duplicates are the analysis' business (it
# reports them with their sample ranges rather than refusing the file).
ENCODER_LOG = TableSchema(
    "encoder log",
    (
        _T,
        Column("a_counts", "int", required=False),
        Column("b_counts", "int", required=False),
        Column("c_counts", "int", required=False),
        Column("d_counts", "int", required=False),
    ),
)

# The hexapod controller's readback: the strut lengths in force. A row says "from
# t_s on, until the next row, the struts are at nominal plus these changes": a
# controller (or a bridge) sends one whenever the lengths change, and may repeat
# it as a heartbeat. The monitor pairs every PSD frame and FBG window with the
# lengths in force when it was taken; without this stream it can only assume that
# its own command is in force (true of the twin, never of a replay).
ACTUATORS = TableSchema(
    "hexapod actuators",
    (
        _T,
        *(
            Column(f"l{i}_mm", "float", description=f"strut L{i}: length change from nominal, "
                   "mm (positive: longer), in force after t_s")
            for i in range(1, 7)
        ),
    ),
    # no key: two rows at one t_s (two sources, a restart) are kept, the later in file
    # order in force (the store takes them, so an export must write them)
)  # fmt: skip


def _strain_values_need_status(cols: Mapping[str, np.ndarray]):
    """A strain row with a usable status (``ok``, ``step``) must carry a number."""
    usable = np.isin(cols["status"], ("ok", "step"))
    bad = usable & np.isnan(cols["strain"])
    if bad.any():
        return bad, "strain", "NaN strain with a usable status (a lost sample must say 'lost')"
    return None


STRAINS = TableSchema(
    "strains",
    (
        _T,
        Column("sensor", "str"),
        Column(
            "strain", "float", nullable=True, description="dimensionless; NaN unless ok or step"
        ),
        Column(
            "status",
            "str",
            choices=(
                "ok",
                "step",
                "lost",
                "implausible",
                "out-of-band",
                "spike",
                "no-temperature",
            ),
        ),
        Column(
            "delta_t_k",
            "float",
            nullable=True,
            required=False,
            description="compensating temperature above the reference, K; NaN: unknown",
        ),
    ),
    key=("t_s", "sensor"),
    checks=(_strain_values_need_status,),
)


def _wide(name: str, names, suffix: str, column: Column) -> TableSchema:
    names = tuple(names)
    if not names:
        raise InputError(f"{name}: no sensor names (the configuration names none)")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{name}: sensor name(s) {dup} given twice")
    cols = tuple(
        Column(f"{n}{suffix}", column.kind, True, column.nullable, column.finite, column.minimum,
               column.choices, f"{n}: {column.description}", column.minimum_exclusive)
        for n in names
    )  # fmt: skip
    return TableSchema(name, (_T, *cols), key=("t_s",))


def fbg_wide_schema(names) -> TableSchema:
    """The wide FBG wavelengths format: ``t_s`` plus one ``<grating>_nm`` column each.

    Parameters
    ----------
    names : sequence of str
        The gratings of the configuration (strain and FBG temperature sensors).

    Returns
    -------
    TableSchema
        Key ``t_s`` (one row per instant); every grating column required
        (NaN: peak lost), any other column refused, both named in the error.

    Raises
    ------
    InputError
        No names, or a name given twice.
    """
    return _wide("FBG wavelengths (wide)", names, "_nm", FBG_WAVELENGTHS.column("wavelength_nm"))


def temperatures_wide_schema(names) -> TableSchema:
    """The wide temperatures format: ``t_s`` plus one ``<sensor>_c`` column per thermometer.

    Parameters
    ----------
    names : sequence of str
        The thermometers of the configuration.

    Returns
    -------
    TableSchema
        Key ``t_s``; every thermometer column required (NaN: no reading).

    Raises
    ------
    InputError
        No names, or a name given twice.
    """
    return _wide("temperatures (wide)", names, "_c", TEMPERATURES.column("temperature_c"))


def fbg_strains_wide_schema(names) -> TableSchema:
    """The wide strains format: ``t_s`` plus ``<g>_strain``, ``<g>_status`` and
    ``<g>_delta_t_k`` per strain grating (the long ``strains`` columns, one row per instant).

    Parameters
    ----------
    names : sequence of str
        The strain gratings of the configuration.

    Returns
    -------
    TableSchema
        Key ``t_s``; ``<g>_delta_t_k`` optional (all or none, as the long one).

    Raises
    ------
    InputError
        No names, or a name given twice.
    """
    base = _wide("strains (wide)", names, "_strain", STRAINS.column("strain"))
    cols = list(base.columns)
    for n in tuple(names):
        st = STRAINS.column("status")
        dt = STRAINS.column("delta_t_k")
        cols.append(Column(f"{n}_status", "str", choices=st.choices, description=f"{n}: status"))
        cols.append(
            Column(f"{n}_delta_t_k", "float", required=False, nullable=True,
                   description=f"{n}: {dt.description}")
        )  # fmt: skip

    def usable_needs_strain(cols: Mapping[str, np.ndarray]):
        for n in tuple(names):
            bad = np.isnan(cols[f"{n}_strain"])
            if not bad.any():  # the status test (object cells: slow) only where needed
                continue
            bad &= np.isin(cols[f"{n}_status"], ("ok", "step"))
            if bad.any():
                return (
                    bad,
                    f"{n}_strain",
                    "NaN strain with a usable status (a lost sample must say 'lost')",
                )
        return None

    return TableSchema(base.name, tuple(cols), key=("t_s",), checks=(usable_needs_strain,))


def wide_names(header, suffix: str) -> tuple[str, ...]:
    """Sensor names of a wide header's ``<name><suffix>`` columns, in header order.

    Parameters
    ----------
    header : sequence of str
        Column names.
    suffix : str
        ``"_nm"``, ``"_c"`` or ``"_strain"``.

    Returns
    -------
    tuple of str
    """
    return tuple(h[: -len(suffix)] for h in header if h.endswith(suffix) and len(h) > len(suffix))


def is_wide(header) -> bool:
    """Whether a table header is a wide one (``t_s`` and no ``sensor`` column).

    Parameters
    ----------
    header : sequence of str

    Returns
    -------
    bool
    """
    h = list(header)
    return "t_s" in h and "sensor" not in h


def read_header(path) -> list[str]:
    """The column names of a CSV or Parquet table (by suffix), without reading its rows.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of str

    Raises
    ------
    DataFormatError
        No such file, or a header that cannot be read.
    """
    p = Path(path)
    if not p.exists():
        raise DataFormatError(f"{p}: no such file")
    try:
        if p.suffix.lower() in (".parquet", ".pq"):
            import pyarrow as pa
            import pyarrow.parquet as pq

            from .tables import _arrow_message

            try:
                return [str(n) for n in pq.read_schema(p).names]
            except pa.ArrowException as exc:
                raise DataFormatError(
                    f"{p}: not a readable Parquet file: {_arrow_message(exc)}"
                ) from None
        with p.open("r", encoding="utf-8-sig", newline="") as f:
            return [h.strip().strip('"') for h in f.readline().rstrip("\r\n").split(",")]
    except DataFormatError:
        raise
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataFormatError(f"{p}: cannot read the header ({exc})") from None


#: kinds with a wide form (``t_s`` plus one column per sensor) and its column suffix
_WIDE = {"wavelengths": "_nm", "temperatures": "_c", "strains": "_strain"}


def schema_for(kind: str, header) -> TableSchema:
    """The schema of ``kind`` (a key of :data:`SCHEMAS`) that fits a file's header: the
    wide form of ``wavelengths``, ``temperatures`` or ``strains`` when the header is wide
    (:func:`is_wide`), with the sensors it names, else the long one.

    Parameters
    ----------
    kind : str
    header : sequence of str
        The file's column names (:func:`read_header`).

    Returns
    -------
    TableSchema
        Any column the wide form does not explain is still refused by the reader.
    """
    h = list(header)
    if kind in _WIDE and is_wide(h):
        names = wide_names(h, _WIDE[kind])
        if names and len(set(names)) == len(names):
            build = {
                "wavelengths": fbg_wide_schema,
                "temperatures": temperatures_wide_schema,
                "strains": fbg_strains_wide_schema,
            }[kind]
            return build(names)
    return SCHEMAS[kind]


ELEVATIONS = TableSchema(
    "elevations",
    (_T, Column("elevation_deg", "float")),
    key=("t_s",),
)

#: The FBG twin's pitch per time (``antmet fbg simulate --pitches-out``, read by
#: ``fbg solve --pitches``): measured from the zenith, ``elevation = 90 - pitch``
#: (docs/conventions.md). ``elevations`` files from before named this column
#: ``elevation_deg``; ``fbg solve`` still reads them, with a deprecation warning.
PITCHES = TableSchema(
    "pitches",
    (_T, Column("pitch_deg", "float", description="from the zenith: 90 - elevation")),
    key=("t_s",),
)

LEG_DISPLACEMENTS = TableSchema(
    "leg displacements",
    (
        _T,
        Column("leg", "str"),
        *(Column(n, "float", nullable=True) for n in POSE_FIELDS),
        Column("status", "str", choices=("ok", "degraded", "inconsistent", "unobservable")),
        Column("chi2", "float", nullable=True, required=False, description="leg fit residual chi2"),
        Column("chi2_dof", "int", required=False, minimum=0, description="its degrees of freedom"),
        Column(
            "excluded_sensor",
            "str",
            nullable=True,
            required=False,
            description="grating identified as faulty and left out; empty: none",
        ),
        Column(
            "suspect_sensor",
            "str",
            nullable=True,
            required=False,
            description="an inconsistent leg's candidate explanations (gratings, "
            "temperature sensors), best first; empty: none",
        ),
    ),
    key=("t_s", "leg"),
)

#: Schema by the name used on the command line (``antmet data check KIND``).
SCHEMAS: dict[str, TableSchema] = {
    "spots": SPOTS,
    "beams": BEAM_CALIBRATION,
    "poses": POSES,
    "wavelengths": FBG_WAVELENGTHS,
    "temperatures": TEMPERATURES,
    "encoders": ENCODER_LOG,
    "actuators": ACTUATORS,
    "strains": STRAINS,
    "elevations": ELEVATIONS,
    "pitches": PITCHES,
    "legs": LEG_DISPLACEMENTS,
}


# ---------------------------------------------------------------------------
# The monitor's output streams (antenna_metrology.pipeline.chains, docs/monitor.md
# "Pipeline"): every row carries its status and one-sigma columns.

_SIGMA_FIELDS = tuple(
    n.replace("_mm", "_sigma_mm").replace("_deg", "_sigma_deg") for n in POSE_FIELDS
)


def _pose_columns(sigma: bool = True) -> tuple[Column, ...]:
    cols = tuple(Column(n, "float", nullable=True) for n in POSE_FIELDS)
    if sigma:
        cols += tuple(Column(n, "float", nullable=True) for n in _SIGMA_FIELDS)
    return cols


MONITOR_PSD_POSES = TableSchema(
    "psd poses",
    (
        _FRAME,
        _T,
        *_pose_columns(),
        Column("status", "str", description="the PSD solve's status (poses table)"),
        Column("chi2", "float", nullable=True),
        Column("dof", "int", minimum=0),
        Column("p_value", "float", nullable=True),
        Column("rejected", "str", nullable=True, description="spots dropped, detector/beam;..."),
    ),
    key=("frame",),
)

MONITOR_PLATFORM_POSES = TableSchema(
    "platform poses",
    (
        _T,
        *_pose_columns(),
        Column("status", "str", description="the FBG platform solve's status"),
        Column("samples", "int", minimum=0, description="1 kHz samples averaged per grating"),
        Column("pitch_deg", "float", nullable=True, description="pitch for gravity, 90 - el"),
        Column("pitch_from", "str", description="encoders or static"),
        Column("excluded", "str", nullable=True, description="gratings left out; ;-joined"),
    ),
    key=("t_s",),
)

MONITOR_SUBREFLECTOR_POSES = TableSchema(
    "subreflector poses",
    (
        _T,
        *_pose_columns(),
        Column("status", "str", description="ok, degraded, inconsistent, no-data"),
        Column("fusion", "str", description="fuse_poses status: ok, inconsistent, single, none"),
        Column("estimate", "str", description="fused, psd or fbg"),
        Column("chi2", "float", nullable=True, description="PSD - FBG agreement chi2"),
        Column("dof", "int", minimum=0),
        Column("p_value", "float", nullable=True),
        Column("fbg_dt_s", "float", nullable=True, description="FBG time - PSD frame time"),
    ),
    key=("t_s",),
)

MONITOR_STRUTS = TableSchema(
    "struts",
    (
        _T,
        *(Column(f"l{i}_mm", "float", nullable=True) for i in range(1, 7)),
        *(Column(f"l{i}_target_mm", "float", nullable=True) for i in range(1, 7)),
        *(Column(f"l{i}_sigma_mm", "float", nullable=True) for i in range(1, 7)),
        Column("status", "str", description="ok, degraded, fault"),
        Column("command", "str", description="StrutCommander status (moved, dead-band, ...)"),
        Column("applied", "int", minimum=0, description="1: corrections applied"),
        Column("estimate", "str", description="estimate used: fused, psd, fbg or none"),
    ),
    key=("t_s",),
)

MONITOR_ELEVATION = TableSchema(
    "elevation",
    (
        _T,
        Column("elevation_deg", "float", nullable=True, description="from the scale D (C)"),
        Column("correction_deg", "float", nullable=True, description="modelled D - C error"),
        Column("sigma_deg", "float", nullable=True, description="its one-sigma"),
        Column("status", "str", description="ok, degraded, fault, no-data (of the correction)"),
        Column("direction", "int", description="+1 up, -1 down, 0 unknown"),
    ),
    key=("t_s",),
)

MONITOR_STRAINS = TableSchema(
    "monitor strains",
    (
        _T,
        Column("sensor", "str", description="grating name from the configuration"),
        Column("leg", "str", description="the leg the grating is on"),
        Column(
            "strain",
            "float",
            nullable=True,
            description="mean temperature-compensated strain over the window (1); NaN: none",
        ),
        Column("samples", "int", minimum=0, description="1 kHz samples averaged"),
        Column("status", "str", description="ok, stuck, no-data"),
    ),
    key=("t_s", "sensor"),
)

MONITOR_TRUTH = TableSchema(
    "twin truth",
    (
        _T,
        *(Column(f"subreflector_{n}", "float") for n in POSE_FIELDS),
        *(Column(f"platform_{n}", "float") for n in POSE_FIELDS),
        Column("elevation_deg", "float", nullable=True, description="true elevation"),
        Column(
            "bearing_deg",
            "float",
            nullable=True,
            description="true bearing error: what correction_deg estimates",
        ),
    ),
    key=("t_s",),
)

#: the monitor's output streams, by store table name
MONITOR_OUTPUTS: dict[str, TableSchema] = {
    "psd_poses": MONITOR_PSD_POSES,
    "platform_poses": MONITOR_PLATFORM_POSES,
    "subreflector_poses": MONITOR_SUBREFLECTOR_POSES,
    "struts": MONITOR_STRUTS,
    "elevation": MONITOR_ELEVATION,
    "strain_windows": MONITOR_STRAINS,
    "twin_truth": MONITOR_TRUTH,
}
SCHEMAS.update(MONITOR_OUTPUTS)
