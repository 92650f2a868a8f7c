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

from ..config.models import PsdSection
from ..frames import POSE_FIELDS, compose
from .crlb import crlb
from .model import Layout

__all__ = ["DesignSpec", "build_layout", "design", "evaluate_layout"]


@dataclass(frozen=True)
class DesignSpec:
    """Requirements and hardware limits of a PSD laser array."""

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


def build_layout(
    spec: DesignSpec, n_det: int, inclination_deg: float, pitch_mm: float | None = None
) -> PsdSection:
    """The ``[psd]`` section of one candidate layout (body frame at the detectors' centre)."""
    pitch = spec.detector_size_mm / 2.0 * 0.98 if pitch_mm is None else pitch_mm
    alpha = np.deg2rad(inclination_deg)
    r = spec.mount_radius_mm
    rot = np.deg2rad(spec.range_deg)
    lateral = spec.range_mm + r * rot
    excursion = lateral + np.tan(alpha) * (spec.range_mm + r * rot) + spec.detector_size_mm / 2
    m = int(np.ceil(2 * excursion / pitch)) + 1
    offs = (np.arange(m) - (m - 1) / 2) * pitch
    dets, beams = [], []
    for k in range(n_det):
        phi = 2 * np.pi * k / n_det
        c = np.array([r * np.cos(phi), r * np.sin(phi)])
        dets.append(
            {
                "name": f"psd{k + 1}",
                "noise_um": spec.noise_um,
                "resolution_um": 0.0,
                "size_mm": [spec.detector_size_mm] * 2,
                "mount": {"x_mm": c[0], "y_mm": c[1], "rx_deg": 180.0},
            }
        )
        for i, j in itertools.product(range(m), range(m)):
            psi = phi + 2 * np.pi / 3 * ((i + 2 * j) % 3)
            d = np.array([np.sin(alpha) * np.cos(psi), np.sin(alpha) * np.sin(psi), np.cos(alpha)])
            p = np.array([c[0] + offs[i], c[1] + offs[j], spec.distance_mm])
            o = p - spec.distance_mm / np.cos(alpha) * d
            beams.append(
                {
                    "name": f"b{k + 1}-{i}-{j}",
                    "origin_mm": o.tolist(),
                    "direction": d.tolist(),
                    "detector": f"psd{k + 1}",
                }
            )
    return PsdSection.model_validate(
        {"body_nominal": {"z_mm": spec.distance_mm}, "detectors": dets, "beams": beams}
    )


def _range_samples(spec: DesignSpec) -> np.ndarray:
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))
    rng = np.random.default_rng(spec.seed)
    inner = rng.uniform(-1, 1, size=(max(spec.n_samples - 64, 0), 6))
    s = np.concatenate([corners, inner, np.zeros((1, 6))])
    return s * np.array([spec.range_mm] * 3 + [spec.range_deg] * 3)


def evaluate_layout(psd: PsdSection, spec: DesignSpec) -> dict[str, Any]:
    """Coverage and worst-case bound of a layout over the motion range."""
    lay = Layout.from_config(psd)
    deltas = _range_samples(spec)
    poses = compose(lay.body_nominal, deltas)
    sd, sb = lay.all_slots()
    _, _, inside, _ = lay.predict(poses, sd, sb)
    per_det = np.stack([inside[:, sd == d].sum(1) for d in range(len(lay.detector_names))], 1)
    bound = crlb(lay, poses, noise_um=spec.noise_um)
    worst = bound.sigma.max(0)
    target = np.array([spec.target_sigma_mm] * 3 + [spec.target_sigma_deg] * 3)
    return {
        "detectors": len(lay.detector_names),
        "beams": len(lay.beam_names),
        "min_spots_per_detector": int(per_det.min()),
        "coverage_ok": bool(per_det.min() >= spec.min_beams),
        "worst_sigma": {k: float(v) for k, v in zip(POSE_FIELDS, worst, strict=True)},
        "worst_condition": float(bound.condition.max()),
        "meets_target": bool(per_det.min() >= spec.min_beams and np.all(worst <= target)),
        "samples": len(deltas),
    }


def design(spec: DesignSpec) -> dict[str, Any]:
    """Search detector count and inclination; the first layout (fewest beams,
    smallest inclination) that meets the targets, else the best found.

    Returns the evaluation of every candidate tried, the chosen one and its
    ``[psd]`` section as a plain dict (for TOML output).
    """
    tried = []
    best = None
    for alpha in sorted(a for a in spec.inclinations_deg if a <= spec.max_inclination_deg):
        for n_det in sorted(spec.n_detectors):
            psd = build_layout(spec, n_det, alpha)
            ev = evaluate_layout(psd, spec)
            ev.update({"inclination_deg": alpha, "n_detectors": n_det})
            tried.append(ev)
            score = max(
                ev["worst_sigma"][k]
                / (spec.target_sigma_mm if k.endswith("_mm") else spec.target_sigma_deg)
                for k in POSE_FIELDS
            )
            if ev["coverage_ok"] and (best is None or score < best[0]):
                best = (score, ev, psd)
            if ev["meets_target"]:
                return {"chosen": ev, "layout": psd, "tried": tried, "met": True}
    if best is None:
        return {"chosen": None, "layout": None, "tried": tried, "met": False}
    return {"chosen": best[1], "layout": best[2], "tried": tried, "met": False}
