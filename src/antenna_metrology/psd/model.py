"""The one forward model of the optical chain: pose -> 2D spots, with its Jacobian.

Lin et al. 2022, Sec. 2-3 (Eq. 6-8: a beam is a line, a spot is where it meets
the detector plane). A *layout* holds the beams (lines in the antenna frame) and the detectors
(planes on the subreflector body, each with its mount pose ``detector2body``).
An observation *slot* is a (detector, beam) pair; a frame's data are the spots
``(u_mm, v_mm)`` of some slots, NaN where not observed.

Jacobian (derived in docs/psd.md): perturb the body pose as
``t <- t + dt``, ``R <- exp([dtheta]x) R`` (rotation vector ``dtheta`` in the
antenna frame). In the detector frame the beam is ``a = R_D^T (o - c_D)``,
``b = R_D^T d`` and the spot is ``uv = a_xy - (a_z / b_z) b_xy``; then

    da = -R_D^T dt + R_D^T [o - t]x dtheta,     db = R_D^T [d]x dtheta.

Euler-angle derivatives follow from ``dtheta = E(rx, ry, rz) d(rx, ry, rz)``
with ``E = [Rz Ry e_x, Rz e_y, e_z]`` (columns), so the Jacobian with respect to
the pose vector is exact for the convention of docs/conventions.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError, ShapeError
from ..frames import (
    POSE_FIELDS,
    pose_difference,
    rotation_from_euler_deg,
    rt_from_pose,
    transform_points,
)

if TYPE_CHECKING:  # the schema is read by duck typing only (no pydantic at run time)
    from ..config.models import PsdSection

__all__ = ["Layout", "check_slots", "euler_rate_matrix", "relative_poses", "unit_direction"]

FloatArray = NDArray[np.float64]
_GRAZING = np.cos(np.deg2rad(89.9))


def euler_rate_matrix(r_deg: ArrayLike) -> FloatArray:
    """``E`` with ``omega = E @ d(rx, ry, rz)`` for ``R = Rz Ry Rx`` (rates in rad).

    ``omega`` is the rotation vector of a left (antenna-frame) perturbation.

    Parameters
    ----------
    r_deg : array_like, shape (..., 3)
        Euler angles ``(rx, ry, rz)`` (deg) of the convention of docs/conventions.md.

    Returns
    -------
    ndarray, shape (..., 3, 3)
        Columns ``Rz Ry e_x``, ``Rz e_y``, ``e_z`` (dimensionless).
    """
    r = np.deg2rad(np.asarray(r_deg, dtype=float))
    cy, sy = np.cos(r[..., 1]), np.sin(r[..., 1])
    cz, sz = np.cos(r[..., 2]), np.sin(r[..., 2])
    e = np.zeros((*r.shape[:-1], 3, 3))
    # column rx: Rz Ry e_x
    e[..., 0, 0], e[..., 1, 0], e[..., 2, 0] = cz * cy, sz * cy, -sy
    # column ry: Rz e_y
    e[..., 0, 1], e[..., 1, 1] = -sz, cz
    # column rz: e_z
    e[..., 2, 2] = 1.0
    return e


def unit_direction(
    origin_mm: ArrayLike, direction: ArrayLike | None = None, through_mm: ArrayLike | None = None
) -> FloatArray:
    """Unit vector of a beam given by a direction or by a second point.

    Parameters
    ----------
    origin_mm : array_like, shape (3,)
        A point on the beam where the light starts (mm, antenna frame).
    direction : array_like, shape (3,), optional
        Any non-zero length, towards the detectors.
    through_mm : array_like, shape (3,), optional
        A second point on the beam (mm), used when ``direction`` is None.

    Returns
    -------
    ndarray, shape (3,)
        The unit direction.
    """
    if direction is not None:
        d = np.asarray(direction, dtype=float)
    elif through_mm is not None:
        d = np.asarray(through_mm, dtype=float) - np.asarray(origin_mm, dtype=float)
    else:
        raise InputError("a beam needs 'direction' or 'through_mm'")
    if d.shape != (3,):
        raise ShapeError(f"beam direction: expected shape (3,), got {d.shape}")
    if not np.isfinite(d).all():
        raise InputError(f"a beam direction must be finite, got {d.tolist()}")
    # scaled norm: |d| = m |d / m| with m the largest component, so components
    # above ~1e154 (whose squares overflow) and below ~1e-162 (underflow) still work
    m = float(np.max(np.abs(d)))
    if not m > 0:
        raise InputError("a beam direction must not be the zero vector")
    s = d / m
    return s / np.sqrt(float(s @ s))


#: central-difference steps (deg) of :func:`relative_poses`' angle Jacobian (index 3-5)
_REL_STEPS = np.array([0.0] * 3 + [1e-5] * 3)


def relative_poses(
    nominal: ArrayLike, body2antenna: ArrayLike, covariance: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray | None]:
    """Body poses as displacements from the nominal pose, with their covariance.

    The displacement is ``pose_difference(nominal, body2antenna)`` (docs/conventions.md:
    the motion in the nominal body's own axes), what ``psd simulate --relative`` and
    ``antmet twin poses`` take; ``compose(nominal, displacement)`` gives the pose back.

    Parameters
    ----------
    nominal : array_like, shape (6,)
        ``body_nominal`` (mm, deg).
    body2antenna : array_like, shape (N, 6)
        Body poses (mm, deg); NaN rows stay NaN.
    covariance : array_like, shape (N, 6, 6), optional
        Their covariance in (mm, deg); propagated to first order through the
        displacement (exact for the translations, which only turn by the nominal
        rotation; central differences for the angles unless the nominal pose has none).

    Returns
    -------
    displacement : ndarray, shape (N, 6)
    covariance : ndarray, shape (N, 6, 6) or None
        None when no covariance was given.
    """
    n0 = np.asarray(nominal, dtype=float)
    p = np.asarray(body2antenna, dtype=float)
    if n0.shape != (6,) or p.ndim != 2 or p.shape[1] != 6:
        raise ShapeError(
            f"relative_poses: expected nominal (6,) and poses (N, 6), got {n0.shape} and {p.shape}"
        )
    d = pose_difference(n0, p)
    if covariance is None:
        return d, None
    c = np.asarray(covariance, dtype=float)
    if c.shape != (p.shape[0], 6, 6):
        raise ShapeError(f"relative_poses: expected covariance (N, 6, 6), got {c.shape}")
    # the translation turns by the nominal rotation (exact, R_n^T) and does not depend on
    # the angles; the angles do not depend on the translation; angles by central
    # differences, or exactly the identity when the nominal pose does not rotate
    jac = np.zeros((p.shape[0], 6, 6))
    jac[:, :3, :3] = rotation_from_euler_deg(n0[3:]).T
    if np.any(n0[3:]):
        e = np.eye(6)[3:] * _REL_STEPS
        x = np.concatenate([p[:, None, :] + e, p[:, None, :] - e], axis=1)  # (N, 6, 6)
        y = pose_difference(n0, x)[..., 3:]
        jac[:, 3:, 3:] = np.swapaxes((y[:, :3] - y[:, 3:]) / (2.0 * _REL_STEPS[3:])[:, None], 1, 2)
    else:
        jac[:, 3:, 3:] = np.eye(3)
    return d, jac @ c @ np.swapaxes(jac, 1, 2)


def _pose_of(spec: Any) -> FloatArray:
    """A schema pose (attributes ``x_mm`` ... ``rz_deg``) as the vector (6,)."""
    return np.array([float(getattr(spec, k)) for k in POSE_FIELDS])


def check_slots(layout: Layout, slot_det: ArrayLike, slot_beam: ArrayLike):
    """Slot index arrays as int64, checked against the layout.

    Parameters
    ----------
    layout : Layout
    slot_det, slot_beam : array_like of int, shape (S,)

    Returns
    -------
    slot_det, slot_beam : ndarray of int64, shape (S,)

    Raises
    ------
    ShapeError
        Not two 1-D arrays of the same length.
    InputError
        An index outside the layout's detectors or beams.
    """
    sd = np.asarray(slot_det, dtype=np.int64)
    sb = np.asarray(slot_beam, dtype=np.int64)
    if sd.ndim != 1 or sd.shape != sb.shape:
        raise ShapeError(
            f"slots: expected slot_det and slot_beam of one shape (S,), got {sd.shape}, {sb.shape}"
        )
    if sd.size and (sd.min() < 0 or sd.max() >= len(layout.detector_names)):
        raise InputError("slot_det: detector index out of range")
    if sb.size and (sb.min() < 0 or sb.max() >= len(layout.beam_names)):
        raise InputError("slot_beam: beam index out of range")
    return sd, sb


@dataclass(frozen=True, eq=False)
class Layout:
    """Beams and detectors as arrays (compiled from a ``[psd]`` section).

    Attributes
    ----------
    beam_names : tuple of str, length B
    detector_names : tuple of str, length D
    origins_mm, directions : ndarray, shape (B, 3)
        Beam lines in the antenna frame (unit directions).
    mounts : ndarray, shape (D, 6)
        ``detector2body`` poses.
    half_size_mm : ndarray, shape (D, 2)
    noise_mm : ndarray, shape (D,)
        One-sigma spot noise per coordinate.
    resolution_mm : ndarray, shape (D,)
    imaging : ndarray of bool, shape (D,)
        True for imaging detectors (several spots per frame, ids unknown).
    body_nominal : ndarray, shape (6,)
        ``body2antenna`` at rest (mm, deg).
    multiplexed : bool
        Lateral-effect detectors read one beam at a time (``firing = "multiplexed"``);
        False: all beams at once (one centroid per detector).
    beam_detectors : tuple of str, length B or 0
        The detector each beam is aimed at (``""`` if not said); informational.
    poor_fit_p_value : float
        Fit-test threshold of the solvers: a frame whose chi^2 p-value is
        below it is ``poor-fit`` (configured ``poor_fit_p_value``, default 1e-3).

    Construct it from a configuration with :meth:`from_config`, or directly from
    arrays (e.g. :func:`.design.build_layout`); the arrays are not copied.
    Layouts compare and hash by identity.
    """

    beam_names: tuple[str, ...]
    detector_names: tuple[str, ...]
    origins_mm: FloatArray
    directions: FloatArray
    mounts: FloatArray
    half_size_mm: FloatArray
    noise_mm: FloatArray
    resolution_mm: FloatArray
    imaging: NDArray[np.bool_]
    body_nominal: FloatArray
    multiplexed: bool = True
    beam_detectors: tuple[str, ...] = ()
    poor_fit_p_value: float = 1e-3

    @classmethod
    def from_config(cls, psd: PsdSection) -> Layout:
        """Compile a validated ``[psd]`` section (docs/config.md) into arrays.

        Parameters
        ----------
        psd : PsdSection
            Read by attribute only (``beams``, ``detectors``, ``body_nominal``,
            ``firing``), so any object with those attributes works.

        Returns
        -------
        Layout

        Raises
        ------
        InputError
            ``psd`` is None (the configuration has no ``[psd]`` section), or at the
            nominal pose no beam lands on the front of a detector while some land
            on a back face (the mounts face away from the beams: nothing can be
            measured; :meth:`face_counts`).
        """
        if psd is None:
            raise InputError("the configuration has no [psd] section")
        lay = cls(
            beam_names=tuple(b.name for b in psd.beams),
            detector_names=tuple(d.name for d in psd.detectors),
            origins_mm=np.array([b.origin_mm for b in psd.beams], dtype=float),
            directions=np.array(
                [unit_direction(b.origin_mm, b.direction, b.through_mm) for b in psd.beams]
            ),
            mounts=np.array([_pose_of(d.mount) for d in psd.detectors]),
            half_size_mm=np.array([d.size_mm for d in psd.detectors], dtype=float) / 2.0,
            noise_mm=np.array([d.noise_um for d in psd.detectors], dtype=float) * 1e-3,
            resolution_mm=np.array([d.resolution_um for d in psd.detectors], dtype=float) * 1e-3,
            imaging=np.array([d.readout == "imaging" for d in psd.detectors]),
            body_nominal=_pose_of(psd.body_nominal),
            multiplexed=psd.firing == "multiplexed",
            beam_detectors=tuple(b.detector or "" for b in psd.beams),
            poor_fit_p_value=float(getattr(psd, "poor_fit_p_value", 1e-3)),
        )
        front, back = lay.face_counts()
        if front.sum() == 0 and back.sum() > 0:
            names = ", ".join(
                f"{n} ({int(k)})" for n, k in zip(lay.detector_names, back, strict=True) if k
            )
            raise InputError(
                "at the nominal pose every beam that reaches a detector arrives on its back "
                f"face (spots on the back: {names}), so no spot can be measured: the detector "
                "mounts face away from the beams (a detector's active side is its local +z, "
                "facing the oncoming light); turn the mounts by rx_deg = 180 or reverse the "
                "beam directions"
            )
        return lay

    def face_counts(self, body2antenna: ArrayLike | None = None):
        """Spots on each detector's front and back face at one body pose.

        Parameters
        ----------
        body2antenna : array_like, shape (6,), optional
            The body pose (mm, deg); default ``body_nominal``.

        Returns
        -------
        front, back : ndarray of int, shape (D,)
            Beams whose spot lies on the active area, arriving on the front face
            (measured) or on the back face (not measured).
        """
        pose = self.body_nominal if body2antenna is None else np.asarray(body2antenna, float)
        sd, sb = self.all_slots()
        uv, hit, inside, _ = self.predict(pose, sd, sb)
        with np.errstate(invalid="ignore"):
            in_area = hit & np.all(np.abs(uv) <= self.half_size_mm[sd], axis=-1)
        n = len(self.detector_names)
        front = np.bincount(sd[inside], minlength=n)
        back = np.bincount(sd[in_area & ~inside], minlength=n)
        return front, back

    def to_config(self) -> dict[str, Any]:
        """The layout as a plain ``[psd]`` section (TOML-ready, docs/config.md).

        Returns
        -------
        dict
            ``body_nominal``, ``firing``, ``dropout_probability`` (0),
            ``detectors`` and ``beams`` (``origin_mm`` and unit ``direction``),
            in the units of the configuration (mm, deg, um).
        """

        def pose(p: FloatArray) -> dict[str, float]:
            return {k: float(v) for k, v in zip(POSE_FIELDS, p, strict=True)}

        beams = []
        for i, name in enumerate(self.beam_names):
            b: dict[str, Any] = {
                "name": name,
                "origin_mm": self.origins_mm[i].tolist(),
                "direction": self.directions[i].tolist(),
            }
            if self.beam_detectors and self.beam_detectors[i]:
                b["detector"] = self.beam_detectors[i]
            beams.append(b)
        return {
            "body_nominal": pose(self.body_nominal),
            "firing": "multiplexed" if self.multiplexed else "simultaneous",
            "dropout_probability": 0.0,
            "poor_fit_p_value": float(self.poor_fit_p_value),
            "detectors": [
                {
                    "name": name,
                    "mount": pose(self.mounts[i]),
                    "size_mm": (2.0 * self.half_size_mm[i]).tolist(),
                    "resolution_um": float(self.resolution_mm[i] * 1e3),
                    "noise_um": float(self.noise_mm[i] * 1e3),
                    "readout": "imaging" if self.imaging[i] else "lateral-effect",
                }
                for i, name in enumerate(self.detector_names)
            ],
            "beams": beams,
        }

    # ------------------------------------------------------------------ names

    def beam_index(self, name: str) -> int:
        """Index of a beam by name.

        Parameters
        ----------
        name : str
            A beam name of the configuration.

        Returns
        -------
        int
            Its index in ``beam_names``.

        Raises
        ------
        InputError
            An unknown name (the message lists the known ones).
        """
        try:
            return self.beam_names.index(name)
        except ValueError:
            raise InputError(
                f"unknown beam {name!r}; expected one of {list(self.beam_names)}"
            ) from None

    def detector_index(self, name: str) -> int:
        """Index of a detector by name.

        Parameters
        ----------
        name : str
            A detector name of the configuration.

        Returns
        -------
        int
            Its index in ``detector_names``.

        Raises
        ------
        InputError
            An unknown name (the message lists the known ones).
        """
        try:
            return self.detector_names.index(name)
        except ValueError:
            raise InputError(
                f"unknown detector {name!r}; expected one of {list(self.detector_names)}"
            ) from None

    def all_slots(self) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Every (detector, beam) pair.

        Returns
        -------
        slot_det, slot_beam : ndarray of int, shape (D*B,)
            Detector-major order: slot ``d * B + b``.
        """
        d, b = np.meshgrid(
            np.arange(len(self.detector_names)), np.arange(len(self.beam_names)), indexing="ij"
        )
        return d.ravel(), b.ravel()

    # ------------------------------------------------------------------ model

    def predict(
        self,
        body2antenna: ArrayLike,
        slot_det: ArrayLike,
        slot_beam: ArrayLike,
        *,
        jacobian: bool = False,
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], FloatArray | None]:
        """Spots of the slots for body poses.

        The spot of Eq. 6-8 in the detector frame, ``uv = a_xy - (a_z / b_z) b_xy``
        with ``a = R_D^T (o - c_D)``, ``b = R_D^T d`` (module docstring).

        Parameters
        ----------
        body2antenna : array_like, shape (..., 6)
            Body poses (mm, deg).
        slot_det, slot_beam : array_like of int, shape (S,)
            Detector and beam index of each slot.
        jacobian : bool
            Also return d(uv)/d(pose) with the pose in (mm, mm, mm, rad, rad, rad)
            of the pose vector's Euler angles.

        Returns
        -------
        uv_mm : ndarray, shape (..., S, 2)
            NaN where the beam does not meet the plane.
        hit : ndarray of bool, shape (..., S)
            The beam meets the detector plane (in front of its origin).
        inside : ndarray of bool, shape (..., S)
            ... on the detector's front face (the beam travels against the
            detector's +z normal), and the spot lies on the active area.
        jac : ndarray, shape (..., S, 2, 6) or None
        """
        pose = np.asarray(body2antenna, dtype=float)
        if pose.ndim == 0 or pose.shape[-1] != 6:
            raise ShapeError(f"body2antenna: expected shape (..., 6), got {pose.shape}")
        slot_det, slot_beam = check_slots(self, slot_det, slot_beam)
        r_b, t_b = rt_from_pose(pose)
        batch = pose.shape[:-1]
        uv, hit, inside, jac = self.predict_rt(
            r_b.reshape(-1, 3, 3), t_b.reshape(-1, 3), slot_det, slot_beam, jacobian=jacobian
        )
        if jac is not None:
            # rotation-vector columns -> Euler-angle columns: dtheta = E de
            e = euler_rate_matrix(pose.reshape(-1, 6)[:, 3:])
            jac[..., 3:] = jac[..., 3:] @ e[:, None]
            jac = jac.reshape(*batch, *jac.shape[1:])
        s = uv.shape[1]
        return (uv.reshape(*batch, s, 2), hit.reshape(*batch, s), inside.reshape(*batch, s), jac)

    def predict_rt(
        self,
        r_body: FloatArray,
        t_body_mm: FloatArray,
        slot_det: ArrayLike,
        slot_beam: ArrayLike,
        *,
        jacobian: bool = False,
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_], FloatArray | None]:
        """:meth:`predict` for body rotations ``(N, 3, 3)`` and translations ``(N, 3)``.

        The Jacobian columns are (dt_mm, dtheta_rad): translation and the
        rotation vector of a left perturbation ``R <- exp([dtheta]x) R``.

        Parameters
        ----------
        r_body : ndarray, shape (N, 3, 3)
            Body rotations (body to antenna).
        t_body_mm : ndarray, shape (N, 3)
            Body origins in the antenna frame (mm).
        slot_det, slot_beam : array_like of int, shape (S,)
        jacobian : bool

        Returns
        -------
        uv_mm : ndarray, shape (N, S, 2)
        hit, inside : ndarray of bool, shape (N, S)
        jac : ndarray, shape (N, S, 2, 6) or None
            Columns (mm, mm, mm, rad, rad, rad) of ``(dt, dtheta)``.
        """
        sd = np.asarray(slot_det, dtype=np.int64)
        sb = np.asarray(slot_beam, dtype=np.int64)
        r_m, t_m = self._mount_rt()
        r_ms, t_ms = r_m[sd], t_m[sd]  # (S, 3, 3), (S, 3)
        o = self.origins_mm[sb]
        d = self.directions[sb]
        # body frame first (row vectors: v^T R = (R^T v)^T), then each detector:
        # a = R_m^T (R_b^T (o - t_b) - t_m), b = R_m^T R_b^T d
        q = (o[None] - t_body_mm[:, None, :]) @ r_body  # (N, S, 3)
        e = d[None] @ r_body  # (N, S, 3)
        a = np.einsum("nsj,sji->nsi", q - t_ms[None], r_ms)
        b = np.einsum("nsj,sji->nsi", e, r_ms)
        bz = b[..., 2]
        hit = np.abs(bz) > _GRAZING
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(hit, a[..., 2] / np.where(hit, bz, 1.0), np.nan)
        hit &= ratio < 0  # the plane lies ahead of the beam origin: s = -a_z/b_z > 0
        uv = a[..., :2] - ratio[..., None] * b[..., :2]
        uv[~hit] = np.nan
        # the beam must arrive on the detector's front face (against its +z normal)
        facing = bz < 0
        with np.errstate(invalid="ignore"):
            inside = hit & facing & np.all(np.abs(uv) <= self.half_size_mm[sd], axis=-1)
        jac = None
        if jacobian:
            inv_bz = 1.0 / np.where(hit, bz, 1.0)
            gx, gy = b[..., 0] * inv_bz, b[..., 1] * inv_bz
            # d uv / d a = [[1, 0, -gx], [0, 1, -gy]],
            # d uv / d b = [[-ratio, 0, ratio gx], [0, -ratio, ratio gy]];
            # da = -R_D^T dt + [a_t]x R_D^T dtheta, db = [b]x R_D^T dtheta with
            # a_t = R_D^T (o - t_b) = R_m^T q and R_D = R_b R_m. A row w^T of
            # d uv/d(a, b) then gives  d/dt = -(R_D w_a)^T  and
            # d/dtheta = (R_D (w_a x a_t + w_b x b))^T.
            a_t = np.einsum("nsj,sji->nsi", q, r_ms)
            jac = np.empty((*uv.shape[:-1], 2, 6))
            zero = np.zeros_like(gx)
            one = np.ones_like(gx)
            mr = -ratio
            for row, (wa, wb) in enumerate(
                (
                    (np.stack([one, zero, -gx], -1), np.stack([mr, zero, ratio * gx], -1)),
                    (np.stack([zero, one, -gy], -1), np.stack([zero, mr, ratio * gy], -1)),
                )
            ):
                g = np.cross(wa, a_t) + np.cross(wb, b)
                # R_D v = R_b (R_m v): detector to body, then body to antenna
                both = np.einsum("sij,nskj->nski", r_ms, np.stack([wa, g], axis=2))
                out = np.einsum("nij,nskj->nski", r_body, both)
                jac[..., row, :3] = -out[:, :, 0]
                jac[..., row, 3:] = out[:, :, 1]
            jac[~hit] = np.nan
        return uv, hit, inside, jac

    def spots_on_detector(
        self, detector: str, body2antenna: ArrayLike
    ) -> tuple[tuple[str, ...], FloatArray, NDArray[np.bool_]]:
        """Exact spots of every beam on one detector (the same model as :meth:`predict`).

        Parameters
        ----------
        detector : str
            Detector name; :class:`InputError` if unknown.
        body2antenna : array_like, shape (..., 6)
            Body poses (mm, deg).

        Returns
        -------
        beams : tuple of str, length B
        uv_mm : ndarray, shape (..., B, 2)
            Spots in the detector's ``(u, v)`` (mm); NaN where the beam does not
            meet the plane ahead of its origin.
        inside : ndarray of bool, shape (..., B)
            The spot is on the active area and the beam arrives on the front face.
        """
        d = self.detector_index(detector)
        sb = np.arange(len(self.beam_names))
        uv, _, inside, _ = self.predict(body2antenna, np.full(sb.size, d), sb)
        return self.beam_names, uv, inside

    def spot_points_body(self, slot_det: ArrayLike, uv_mm: ArrayLike) -> FloatArray:
        """Spots ``(u, v)`` on their detectors as 3D points in the body frame.

        Parameters
        ----------
        slot_det : array_like of int, shape (S,)
        uv_mm : array_like, shape (..., S, 2)

        Returns
        -------
        ndarray, shape (..., S, 3)
            ``mount @ (u, v, 0)`` (mm, body frame).

        Raises
        ------
        InputError
            A detector index outside the layout.
        ShapeError
            ``uv_mm`` not (..., S, 2) for the S slots.
        """

        uv = np.asarray(uv_mm, dtype=float)
        if uv.ndim < 2 or uv.shape[-1] != 2:
            raise ShapeError(f"uv_mm: expected shape (..., S, 2), got {uv.shape}")
        sd = np.asarray(slot_det, dtype=np.int64)
        if sd.ndim != 1 or sd.size != uv.shape[-2]:
            raise ShapeError(
                f"slot_det: expected shape ({uv.shape[-2]},) for uv_mm {uv.shape}, got {sd.shape}"
            )
        n_det = len(self.detector_names)
        if sd.size and (sd.min() < 0 or sd.max() >= n_det):
            raise InputError(
                f"slot_det: detector index out of range 0..{n_det - 1}: "
                f"{sd[(sd < 0) | (sd >= n_det)][:10].tolist()}"
            )
        uv0 = np.concatenate([uv, np.zeros((*uv.shape[:-1], 1))], axis=-1)
        return transform_points(self.mounts[sd], uv0[..., None, :])[..., 0, :]

    def _mount_rt(self) -> tuple[FloatArray, FloatArray]:
        cached = self.__dict__.get("_mount_cache")
        if cached is None:
            cached = rt_from_pose(self.mounts)
            object.__setattr__(self, "_mount_cache", cached)
        return cached

    def rotation_nominal(self) -> FloatArray:
        """Rotation matrix of the nominal body pose, shape (3, 3)."""
        return rotation_from_euler_deg(self.body_nominal[3:])
