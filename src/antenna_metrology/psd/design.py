"""Laser-array design: coverage over the motion range and the worst-case bound.

The paper's Fig. 4 asks that the beams cover the detector's whole motion so
that it always sees at least three. This module lays out such an array and
evaluates it, then searches the few parameters that matter:

* ``n_detectors`` PSDs on a circle of radius ``mount_radius_mm`` on the body,
  facing the emitters ``distance_mm`` away;
* per detector, a square grid of beams of pitch ``pitch_mm`` (at most half the
  detector side, so that any detector-sized window holds >= 4 grid points)
  extending over the spot's excursion across the range;
* each beam inclined by ``inclination_deg`` from the body's normal, in one of
  three azimuths 120 deg apart assigned so that every 2 x 2 block of the grid
  holds all three: inclined beams make z and the tilts observable (a spot moves
  ``tan(inclination)`` per mm of detector height), three azimuths separate them
  from the lateral shifts.

The evaluation is dense: all 64 corners of the +-translation / +-rotation box
plus 10 000 seeded random poses inside it (and the nominal pose). A spot counts
only if it lies at least a spot radius (default 1 mm; the paper's spots are
about 2 mm wide) inside the active area. At every pose it counts the spots on
every detector and computes the Cramer-Rao bound (:mod:`.crlb`) from those
spots; it reports the fraction of the sampled range that is covered (every
detector sees ``min_beams`` spots and the bound meets the targets) and the
worst one-sigma per DOF over the covered poses.

Timing: the beams are multiplexed (one beam at a time per PSD). The firing of
each pose is planned from the previous pose: each PSD fires only the beams
predicted to land on it, within a planning margin that covers the largest
motion between two poses (``max_speed_mm_s``, ``max_speed_deg_s`` at the
required pose rate). The plan is checked at the next pose (a beam that hits
but was not fired is a miss). A PSD makes ``psd_reading_rate_hz`` readings per
second, so the achieved pose rate is that rate over the most readings any PSD
needs for one pose.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..frames import POSE_FIELDS, compose
from ..results import Result
from .crlb import crlb
from .model import Layout, unit_direction

__all__ = [
    "DesignResult",
    "DesignSpec",
    "LayoutEvaluation",
    "build_layout",
    "design_array",
    "evaluate_layout",
]


@dataclass(frozen=True)
class DesignSpec:
    """Requirements and hardware limits of a PSD laser array.

    Attributes
    ----------
    distance_mm : float
        Emitters to detectors along the optical axis (mm).
    range_mm, range_deg : float
        The motion range to cover: +- per translation (mm) and rotation (deg).
    noise_um : float
        Spot noise per coordinate (um).
    resolution_um : float
        The detectors' read-out resolution (um, >= 0; 0: no quantisation). The bound
        uses ``noise_um`` with the resolution's ``q^2 / 12``, as the solvers do, and the
        designed layout carries it.
    detector_size_mm : float
        Side of the square active area (mm).
    n_detectors : tuple of int
        Detector counts to try.
    mount_radius_mm : float
        Radius of the detectors' circle on the body (mm).
    max_inclination_deg : float
        Largest beam inclination from the normal to try (deg).
    min_beams : int
        Spots every detector must see everywhere in the range (3: Lin et al.
        2022 Fig. 4, Eq. 9-11 need three).
    target_sigma_mm, target_sigma_deg : float
        One-sigma targets on every DOF over the range (mm, deg).
    n_samples : int
        Poses evaluated: the 64 corners of the range box, ``n_samples - 64``
        seeded random inner ones (default 10 000) and the nominal pose.
    seed : int
    inclinations_deg : tuple of float
        Inclinations tried (deg), smallest first.
    spot_radius_mm : float
        Edge margin: a spot counts only if its centre lies this far inside
        the active area (mm; default 1 mm, a 2 mm wide spot).
    psd_reading_rate_hz : float
        Readings per second of one PSD (one beam per reading; default 10 000,
        a lateral-effect PSD read through a 10 kHz modulated-laser channel).
    pose_rate_hz : float
        Required poses per second (default 100).
    max_speed_mm_s, max_speed_deg_s : float
        Largest speed of the body between poses (default 10 mm/s and
        0.2 deg/s): the motion the firing plan must allow for.
    """

    distance_mm: float = 6000.0
    range_mm: float = 5.0
    range_deg: float = 0.1
    noise_um: float = 1.0
    resolution_um: float = 0.0
    detector_size_mm: float = 10.0
    n_detectors: tuple[int, ...] = (3, 4, 6)
    mount_radius_mm: float = 600.0
    max_inclination_deg: float = 20.0
    min_beams: int = 3
    target_sigma_mm: float = 0.005
    target_sigma_deg: float = 0.0005
    n_samples: int = 10_064
    seed: int = 0
    inclinations_deg: tuple[float, ...] = field(default=(2.0, 5.0, 10.0, 15.0, 20.0))
    spot_radius_mm: float = 1.0
    psd_reading_rate_hz: float = 10_000.0
    pose_rate_hz: float = 100.0
    max_speed_mm_s: float = 10.0
    max_speed_deg_s: float = 0.2


@dataclass
class LayoutEvaluation(Result):
    """Coverage and worst-case Cramer-Rao bound of one layout over the motion range.

    Attributes
    ----------
    detectors, beams : int
    min_spots_per_detector : int
        Fewest spots (a spot radius inside the active area) any detector sees
        at any sampled pose.
    coverage_ok : bool
        ``min_spots_per_detector >= spec.min_beams`` at every sampled pose.
    worst_sigma : dict of str -> float
        Largest one-sigma per pose component over the covered samples (mm,
        deg); inf where some covered pose does not observe it.
    worst_condition : float
        Largest normalised Fisher condition number over the samples.
    meets_target : bool
        Covered fraction 1, bound within the targets everywhere, and the
        achieved pose rate at least the required one.
    samples : int
    covered_fraction : float
        Fraction of the sampled poses where every detector sees
        ``min_beams`` spots and every one-sigma meets its target.
    spot_radius_mm : float
        The edge margin used (mm).
    readings_per_psd_per_pose : int
        Most beams any PSD must fire for one pose (planned from the previous
        pose).
    mean_readings_per_psd_per_pose : float
    plan_misses : int
        Beams that hit a detector at the next pose but were not planned
        (0: the plan is complete over the samples).
    pose_rate_hz : float
        Achieved pose rate: ``psd_reading_rate_hz / readings_per_psd_per_pose``.
    required_pose_rate_hz, psd_reading_rate_hz : float
    inclination_deg : float or None
        Beam inclination of a designed layout (deg).
    n_detectors : int or None
    """

    detectors: int
    beams: int
    min_spots_per_detector: int
    coverage_ok: bool
    worst_sigma: dict[str, float]
    worst_condition: float
    meets_target: bool
    samples: int
    covered_fraction: float = 0.0
    spot_radius_mm: float = 0.0
    readings_per_psd_per_pose: int = 0
    mean_readings_per_psd_per_pose: float = 0.0
    plan_misses: int = 0
    pose_rate_hz: float = 0.0
    required_pose_rate_hz: float = 0.0
    psd_reading_rate_hz: float = 0.0
    inclination_deg: float | None = None
    n_detectors: int | None = None


@dataclass
class DesignResult(Result):
    """Outcome of :func:`design_array`.

    Attributes
    ----------
    met : bool
        The chosen layout meets the targets.
    chosen : LayoutEvaluation or None
        The first layout meeting the targets, else the best covering one, else None.
    tried : list of LayoutEvaluation
        Every candidate evaluated, in order.
    layout : Layout or None
        The chosen layout (not in :meth:`as_dict`; write it with
        :meth:`.model.Layout.to_config`).
    """

    met: bool
    chosen: LayoutEvaluation | None
    tried: list[LayoutEvaluation]
    layout: Layout | None = None

    def as_dict(self) -> dict[str, Any]:
        """``met``, ``chosen`` and ``tried`` as JSON types (the layout left out)."""
        return {
            "met": self.met,
            "chosen": None if self.chosen is None else self.chosen.as_dict(),
            "tried": [t.as_dict() for t in self.tried],
        }


#: Grid pitch as a fraction of half the usable side (the side less two spot
#: radii): just under, so that any usable window holds >= 2 x 2 grid points.
_PITCH_FRACTION = 0.98


def build_layout(
    spec: DesignSpec, n_det: int, inclination_deg: float, pitch_mm: float | None = None
) -> Layout:
    """One candidate layout (body frame at the detectors' centre).

    Parameters
    ----------
    spec : DesignSpec
    n_det : int
        Detectors, on a circle of ``spec.mount_radius_mm``, facing the emitters.
    inclination_deg : float
        Beam inclination from the body normal (deg).
    pitch_mm : float, optional
        Beam grid pitch (mm); default just under half the usable side
        (``detector_size_mm - 2 spot_radius_mm``).

    Returns
    -------
    Layout
        Noise ``spec.noise_um``, resolution ``spec.resolution_um``, ``body_nominal``
        at ``z = spec.distance_mm``.
    """
    usable = spec.detector_size_mm - 2.0 * spec.spot_radius_mm
    pitch = usable / 2.0 * _PITCH_FRACTION if pitch_mm is None else pitch_mm
    alpha = np.deg2rad(inclination_deg)
    r = spec.mount_radius_mm
    rot = np.deg2rad(spec.range_deg)
    lateral = spec.range_mm + r * rot
    excursion = lateral + np.tan(alpha) * (spec.range_mm + r * rot) + spec.detector_size_mm / 2
    m = int(np.ceil(2 * excursion / pitch)) + 1
    offs = (np.arange(m) - (m - 1) / 2) * pitch
    det_names, mounts = [], []
    beam_names, origins, directions, beam_dets = [], [], [], []
    for k in range(n_det):
        phi = 2 * np.pi * k / n_det
        c = np.array([r * np.cos(phi), r * np.sin(phi)])
        det_names.append(f"psd{k + 1}")
        mounts.append([c[0], c[1], 0.0, 180.0, 0.0, 0.0])  # facing the emitters (-z)
        for i, j in itertools.product(range(m), range(m)):
            psi = phi + 2 * np.pi / 3 * ((i + 2 * j) % 3)
            d = np.array([np.sin(alpha) * np.cos(psi), np.sin(alpha) * np.sin(psi), np.cos(alpha)])
            p = np.array([c[0] + offs[i], c[1] + offs[j], spec.distance_mm])
            beam_names.append(f"b{k + 1}-{i}-{j}")
            origins.append(p - spec.distance_mm / np.cos(alpha) * d)
            directions.append(unit_direction(origins[-1], d))
            beam_dets.append(f"psd{k + 1}")
    return Layout(
        beam_names=tuple(beam_names),
        detector_names=tuple(det_names),
        origins_mm=np.array(origins),
        directions=np.array(directions),
        mounts=np.array(mounts),
        half_size_mm=np.full((n_det, 2), spec.detector_size_mm / 2.0),
        noise_mm=np.full(n_det, spec.noise_um * 1e-3),
        resolution_mm=np.full(n_det, spec.resolution_um * 1e-3),
        imaging=np.zeros(n_det, dtype=bool),
        body_nominal=np.array([0.0, 0.0, spec.distance_mm, 0.0, 0.0, 0.0]),
        multiplexed=True,
        beam_detectors=tuple(beam_dets),
    )


def _range_samples(spec: DesignSpec, seed_offset: int = 0) -> np.ndarray:
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))
    rng = np.random.default_rng(spec.seed + seed_offset)
    inner = rng.uniform(-1, 1, size=(max(spec.n_samples - 64, 0), 6))
    s = np.concatenate([corners, inner, np.zeros((1, 6))])
    return s * np.array([spec.range_mm] * 3 + [spec.range_deg] * 3)


def _own_slots(lay: Layout) -> tuple[np.ndarray, np.ndarray]:
    """The (detector, beam) pairs that can hit: each beam on the detector it
    is aimed at, or on every detector when the layout does not say."""
    if lay.beam_detectors and all(lay.beam_detectors):
        sb = np.arange(len(lay.beam_names))
        sd = np.array([lay.detector_index(n) for n in lay.beam_detectors])
        return sd, sb
    return lay.all_slots()


_CHUNK = 2000


def evaluate_layout(lay: Layout, spec: DesignSpec) -> LayoutEvaluation:
    """Coverage, worst-case bound and timing of a layout over the motion range.

    Parameters
    ----------
    lay : Layout
    spec : DesignSpec
        The range, noise, edge margin, rates and targets.

    Returns
    -------
    LayoutEvaluation
    """
    deltas = _range_samples(spec)
    poses = compose(lay.body_nominal, deltas)
    # the solvers' noise: the spot noise with the resolution's quantisation q^2 / 12
    noise_um = float(np.hypot(spec.noise_um, spec.resolution_um / np.sqrt(12.0)))
    sd, sb = _own_slots(lay)
    n_det = len(lay.detector_names)
    target = np.array([spec.target_sigma_mm] * 3 + [spec.target_sigma_deg] * 3)
    margin = np.maximum(lay.half_size_mm - spec.spot_radius_mm, 0.0)[sd]  # (S, 2)
    # the plan: motion between two poses at the required rate, and the spot
    # displacement it can cause (translation, plus rotation about the farthest
    # detector, each with the inclined beams' tan factor), doubled for safety
    step_mm = spec.max_speed_mm_s / spec.pose_rate_hz
    step_rad = np.deg2rad(spec.max_speed_deg_s / spec.pose_rate_hz)
    reach = float(np.abs(lay.mounts[:, :3]).max()) + float(lay.half_size_mm.max())
    cos_min = float(np.abs(lay.directions[:, 2]).min()) if len(lay.directions) else 1.0
    tan_max = np.sqrt(max(1.0 - cos_min**2, 0.0)) / max(cos_min, 1e-9)
    plan_mm = 2.0 * (np.sqrt(3) * step_mm + reach * np.sqrt(3) * step_rad) * (1.0 + tan_max)
    rng = np.random.default_rng(spec.seed + 1)
    worst = np.zeros(6)
    worst_cond = 0.0
    min_spots = np.inf
    covered = 0
    fired_max = 0
    fired_sum = 0.0
    misses = 0
    for lo in range(0, len(poses), _CHUNK):
        p = poses[lo : lo + _CHUNK]
        uv, _, inside, _ = lay.predict(p, sd, sb)
        with np.errstate(invalid="ignore"):
            usable = inside & np.all(np.abs(uv) <= margin, axis=-1)
        per_det = np.stack([usable[:, sd == d].sum(1) for d in range(n_det)], 1)
        min_spots = min(min_spots, int(per_det.min()))
        bound = crlb(lay, p, noise_um=noise_um, slots=(sd, sb), _observed=usable)
        sig = bound.sigma
        ok = (per_det >= spec.min_beams).all(1) & np.all(sig <= target, axis=1)
        covered += int(ok.sum())
        cov_rows = (per_det >= spec.min_beams).all(1)
        if cov_rows.any():
            worst = np.maximum(worst, sig[cov_rows].max(0))
        worst_cond = max(worst_cond, float(np.max(bound.condition)))
        # firing planned from this pose for the next one
        with np.errstate(invalid="ignore"):
            plan = np.isfinite(uv).all(-1) & np.all(
                np.abs(uv) <= lay.half_size_mm[sd] + plan_mm, axis=-1
            )
        fired = np.stack([plan[:, sd == d].sum(1) for d in range(n_det)], 1)
        fired_max = max(fired_max, int(fired.max()))
        fired_sum += float(fired.sum())
        step = np.concatenate(
            [
                rng.uniform(-1, 1, (len(p), 3)) * step_mm,
                rng.uniform(-1, 1, (len(p), 3)) * np.rad2deg(step_rad),
            ],
            axis=1,
        )
        _, _, inside_next, _ = lay.predict(compose(p, step), sd, sb)
        misses += int((inside_next & ~plan).sum())
    rate = spec.psd_reading_rate_hz / max(fired_max, 1)
    frac = covered / len(poses)
    return LayoutEvaluation(
        detectors=n_det,
        beams=len(lay.beam_names),
        min_spots_per_detector=int(min_spots),
        coverage_ok=bool(min_spots >= spec.min_beams),
        worst_sigma={k: float(v) for k, v in zip(POSE_FIELDS, worst, strict=True)},
        worst_condition=worst_cond,
        meets_target=bool(frac == 1.0 and misses == 0 and rate >= spec.pose_rate_hz),
        samples=len(deltas),
        covered_fraction=float(frac),
        spot_radius_mm=float(spec.spot_radius_mm),
        readings_per_psd_per_pose=int(fired_max),
        mean_readings_per_psd_per_pose=fired_sum / (len(poses) * n_det),
        plan_misses=misses,
        pose_rate_hz=float(rate),
        required_pose_rate_hz=float(spec.pose_rate_hz),
        psd_reading_rate_hz=float(spec.psd_reading_rate_hz),
    )


def design_array(spec: DesignSpec | None = None, *, progress=None) -> DesignResult:
    """Search detector count and inclination for a laser array covering the range.

    The first layout (fewest detectors at the smallest inclination) that meets
    the targets is chosen, else the best covering one (smallest worst sigma
    relative to its target). Coverage is the paper's Fig. 4 requirement of at
    least three beams per detector (Eq. 9-11); the bound is :func:`.crlb.crlb`.

    Parameters
    ----------
    spec : DesignSpec, optional
        Default: the issue's target (+-5 mm / +-0.1 deg at 6 m, 1 um noise,
        10 x 10 mm detectors, 0.005 mm / 0.0005 deg).
    progress : callable, optional
        ``progress(iterable, label)`` wrapping the candidates (a progress bar).

    Returns
    -------
    DesignResult
    """
    spec = DesignSpec() if spec is None else spec
    tried: list[LayoutEvaluation] = []
    best = None
    candidates = [
        (alpha, n_det)
        for alpha in sorted(a for a in spec.inclinations_deg if a <= spec.max_inclination_deg)
        for n_det in sorted(spec.n_detectors)
    ]
    if progress is not None:
        candidates = progress(candidates, "layouts")
    for alpha, n_det in candidates:
        lay = build_layout(spec, n_det, alpha)
        ev = evaluate_layout(lay, spec)
        ev.inclination_deg, ev.n_detectors = alpha, n_det
        tried.append(ev)
        score = max(
            ev.worst_sigma[k]
            / (spec.target_sigma_mm if k.endswith("_mm") else spec.target_sigma_deg)
            for k in POSE_FIELDS
        )
        if ev.coverage_ok and (best is None or score < best[0]):
            best = (score, ev, lay)
        if ev.meets_target:
            return DesignResult(met=True, chosen=ev, tried=tried, layout=lay)
    if best is None:
        return DesignResult(met=False, chosen=None, tried=tried, layout=None)
    return DesignResult(met=False, chosen=best[1], tried=tried, layout=best[2])
