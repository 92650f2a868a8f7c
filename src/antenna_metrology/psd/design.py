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

The evaluation samples the range (all 64 corners of the +-translation /
+-rotation box and random poses inside it), counts the spots on every
detector and computes the Cramer-Rao bound (:mod:`.crlb`) at each pose; the
figure of merit is the worst one-sigma per DOF over the samples.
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
        Poses evaluated: the 64 corners of the range box plus random inner ones.
    seed : int
    inclinations_deg : tuple of float
        Inclinations tried (deg), smallest first.
    """

    distance_mm: float = 6000.0
    range_mm: float = 5.0
    range_deg: float = 0.1
    noise_um: float = 1.0
    detector_size_mm: float = 10.0
    n_detectors: tuple[int, ...] = (3, 4, 6)
    mount_radius_mm: float = 600.0
    max_inclination_deg: float = 20.0
    min_beams: int = 3
    target_sigma_mm: float = 0.005
    target_sigma_deg: float = 0.0005
    n_samples: int = 136
    seed: int = 0
    inclinations_deg: tuple[float, ...] = field(default=(2.0, 5.0, 10.0, 15.0, 20.0))


@dataclass
class LayoutEvaluation(Result):
    """Coverage and worst-case Cramer-Rao bound of one layout over the motion range.

    Attributes
    ----------
    detectors, beams : int
    min_spots_per_detector : int
        Fewest spots any detector sees at any sampled pose.
    coverage_ok : bool
        ``min_spots_per_detector >= spec.min_beams``.
    worst_sigma : dict of str -> float
        Largest one-sigma per pose component over the samples (mm, deg).
    worst_condition : float
        Largest normalised Fisher condition number over the samples.
    meets_target : bool
    samples : int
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


#: Grid pitch as a fraction of half the detector side: just under 1/2 of the side,
#: so that any detector-sized window holds >= 2 x 2 grid points (>= 4 spots).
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
        Beam grid pitch (mm); default just under half the detector side.

    Returns
    -------
    Layout
        Noise ``spec.noise_um``, no quantisation, ``body_nominal`` at
        ``z = spec.distance_mm``.
    """
    pitch = spec.detector_size_mm / 2.0 * _PITCH_FRACTION if pitch_mm is None else pitch_mm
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
        resolution_mm=np.zeros(n_det),
        imaging=np.zeros(n_det, dtype=bool),
        body_nominal=np.array([0.0, 0.0, spec.distance_mm, 0.0, 0.0, 0.0]),
        multiplexed=True,
        beam_detectors=tuple(beam_dets),
    )


def _range_samples(spec: DesignSpec) -> np.ndarray:
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))
    rng = np.random.default_rng(spec.seed)
    inner = rng.uniform(-1, 1, size=(max(spec.n_samples - 64, 0), 6))
    s = np.concatenate([corners, inner, np.zeros((1, 6))])
    return s * np.array([spec.range_mm] * 3 + [spec.range_deg] * 3)


def evaluate_layout(lay: Layout, spec: DesignSpec) -> LayoutEvaluation:
    """Coverage and worst-case bound of a layout over the motion range.

    Parameters
    ----------
    lay : Layout
    spec : DesignSpec
        The range, noise and targets.

    Returns
    -------
    LayoutEvaluation
    """
    deltas = _range_samples(spec)
    poses = compose(lay.body_nominal, deltas)
    sd, sb = lay.all_slots()
    _, _, inside, _ = lay.predict(poses, sd, sb)
    per_det = np.stack([inside[:, sd == d].sum(1) for d in range(len(lay.detector_names))], 1)
    bound = crlb(lay, poses, noise_um=spec.noise_um)
    worst = bound.sigma.max(0)
    target = np.array([spec.target_sigma_mm] * 3 + [spec.target_sigma_deg] * 3)
    return LayoutEvaluation(
        detectors=len(lay.detector_names),
        beams=len(lay.beam_names),
        min_spots_per_detector=int(per_det.min()),
        coverage_ok=bool(per_det.min() >= spec.min_beams),
        worst_sigma={k: float(v) for k, v in zip(POSE_FIELDS, worst, strict=True)},
        worst_condition=float(bound.condition.max()),
        meets_target=bool(per_det.min() >= spec.min_beams and np.all(worst <= target)),
        samples=len(deltas),
    )


def design_array(spec: DesignSpec | None = None) -> DesignResult:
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

    Returns
    -------
    DesignResult
    """
    spec = DesignSpec() if spec is None else spec
    tried: list[LayoutEvaluation] = []
    best = None
    for alpha in sorted(a for a in spec.inclinations_deg if a <= spec.max_inclination_deg):
        for n_det in sorted(spec.n_detectors):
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
