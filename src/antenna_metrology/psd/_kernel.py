"""Compiled Levenberg-Marquardt kernel of the ML pose solver (numba, ``fast`` extra).

The same algorithm as :func:`.lm.lm_numpy` (and tested against it to 1e-9), one
frame at a time in compiled code instead of numpy's whole-batch array passes:
the small 3x3 and 6x6 algebra of a frame then costs microseconds, not the
fixed overhead of some 150 numpy calls per iteration. Used automatically when
numba imports; ``ANTMET_NO_NUMBA=1`` turns it off (the tests run both paths).
"""

from __future__ import annotations

import math

import numpy as np

from .._compiled import available, euler_from_rot, mat3, rot_from_euler, so3_exp, solve6
from .._compiled import jit as _jit

# This module is imported only when the compiled path is chosen (:func:`.lm.lm`:
# numba available and a batch above the measured crossover, or already loaded).

_DEG = math.pi / 180.0
_GRAZING = math.cos(math.radians(89.9))

__all__ = ["available", "lm", "track"]


@_jit
def _euler_rate(ry, rz, e):
    cy, sy = math.cos(ry), math.sin(ry)
    cz, sz = math.cos(rz), math.sin(rz)
    e[:, :] = 0.0
    e[0, 0], e[1, 0], e[2, 0] = cz * cy, sz * cy, -sy
    e[0, 1], e[1, 1] = -sz, cz
    e[2, 2] = 1.0


@_jit
def _evaluate(
    pose, rb, r_m, t_m, o, d, uv, mask, inv_sig, prior_mean, prior_isig, r, jac, e, rd, back
):
    """Whitened residuals and Jacobian (Euler columns) of one frame; chi2 (inf if a miss).

    Scalar loops only: no allocation inside (``e``, ``rd`` are scratch).
    """
    s_n = o.shape[0]
    for i in range(r.shape[0]):
        r[i] = 0.0
        for k in range(6):
            jac[i, k] = 0.0
    _euler_rate(pose[4] * _DEG, pose[5] * _DEG, e)
    bad = False
    t0, t1, t2 = pose[0], pose[1], pose[2]
    for s in range(s_n):
        if not mask[s]:
            continue
        mat3(rb, r_m[s], rd)  # R_D = R_b R_m
        c0 = rb[0, 0] * t_m[s, 0] + rb[0, 1] * t_m[s, 1] + rb[0, 2] * t_m[s, 2] + t0
        c1 = rb[1, 0] * t_m[s, 0] + rb[1, 1] * t_m[s, 1] + rb[1, 2] * t_m[s, 2] + t1
        c2 = rb[2, 0] * t_m[s, 0] + rb[2, 1] * t_m[s, 1] + rb[2, 2] * t_m[s, 2] + t2
        rel0, rel1, rel2 = o[s, 0] - c0, o[s, 1] - c1, o[s, 2] - c2
        a0 = rd[0, 0] * rel0 + rd[1, 0] * rel1 + rd[2, 0] * rel2
        a1 = rd[0, 1] * rel0 + rd[1, 1] * rel1 + rd[2, 1] * rel2
        a2 = rd[0, 2] * rel0 + rd[1, 2] * rel1 + rd[2, 2] * rel2
        b0 = rd[0, 0] * d[s, 0] + rd[1, 0] * d[s, 1] + rd[2, 0] * d[s, 2]
        b1 = rd[0, 1] * d[s, 0] + rd[1, 1] * d[s, 1] + rd[2, 1] * d[s, 2]
        b2 = rd[0, 2] * d[s, 0] + rd[1, 2] * d[s, 1] + rd[2, 2] * d[s, 2]
        bz = b2
        back[s] = bz >= 0.0  # arrives on the back face: not observable there
        if abs(bz) <= _GRAZING:
            bad = True
            break
        ratio = a2 / bz
        if ratio >= 0.0:
            bad = True
            break
        isg = inv_sig[s]
        r[2 * s] = (a0 - ratio * b0 - uv[s, 0]) * isg
        r[2 * s + 1] = (a1 - ratio * b1 - uv[s, 1]) * isg
        gx, gy = b0 / bz, b1 / bz
        # a_t = R_D^T (o - t)
        q0, q1, q2 = o[s, 0] - t0, o[s, 1] - t1, o[s, 2] - t2
        at0 = rd[0, 0] * q0 + rd[1, 0] * q1 + rd[2, 0] * q2
        at1 = rd[0, 1] * q0 + rd[1, 1] * q1 + rd[2, 1] * q2
        at2 = rd[0, 2] * q0 + rd[1, 2] * q1 + rd[2, 2] * q2
        for row in range(2):
            if row == 0:
                wa0, wa1, wa2 = 1.0, 0.0, -gx
                wb0, wb1, wb2 = -ratio, 0.0, ratio * gx
            else:
                wa0, wa1, wa2 = 0.0, 1.0, -gy
                wb0, wb1, wb2 = 0.0, -ratio, ratio * gy
            # g = wa x a_t + wb x b
            g0 = wa1 * at2 - wa2 * at1 + wb1 * b2 - wb2 * b1
            g1 = wa2 * at0 - wa0 * at2 + wb2 * b0 - wb0 * b2
            g2 = wa0 * at1 - wa1 * at0 + wb0 * b1 - wb1 * b0
            k_row = 2 * s + row
            for k in range(3):
                jt = -(rd[k, 0] * wa0 + rd[k, 1] * wa1 + rd[k, 2] * wa2)
                jac[k_row, k] = jt * isg
            jth0 = rd[0, 0] * g0 + rd[0, 1] * g1 + rd[0, 2] * g2
            jth1 = rd[1, 0] * g0 + rd[1, 1] * g1 + rd[1, 2] * g2
            jth2 = rd[2, 0] * g0 + rd[2, 1] * g1 + rd[2, 2] * g2
            for k in range(3):  # Euler columns: jth @ E
                jac[k_row, 3 + k] = (jth0 * e[0, k] + jth1 * e[1, k] + jth2 * e[2, k]) * isg
    off = 2 * s_n
    for k in range(6):
        r[off + k] = (pose[k] - prior_mean[k]) * prior_isig[k]
        jac[off + k, k] = prior_isig[k] * (1.0 if k < 3 else 1.0 / _DEG)
    if bad:
        return np.inf
    chi2 = 0.0
    for i in range(r.shape[0]):
        chi2 += r[i] * r[i]
    return chi2


@_jit
def _normal(jac, r, jtj, jtr):
    for i in range(6):
        jtr[i] = 0.0
        for j in range(6):
            jtj[i, j] = 0.0
    for k in range(jac.shape[0]):
        for i in range(6):
            ji = jac[k, i]
            if ji == 0.0:
                continue
            jtr[i] += ji * r[k]
            for j in range(6):
                jtj[i, j] += ji * jac[k, j]


@_jit
def _lm_frames(
    r_m,
    t_m,
    o,
    d,
    uv,
    mask,
    inv_sig,
    start,
    free,
    prior_mean,
    prior_isig,
    max_iter,
    nominal,
    pose_out,
    chi2_out,
    jtj_out,
    iters_out,
    uv_out,
    half,
    inside_out,
    track,
    i0,
    frame_no,
    seed,
    seed_frame,
    chi2_max,
    solvable,
    range_mm,
    range_deg,
    seed_out,
):
    """LM of frames ``i0..`` (all from ``start``), or tracking (``track``): each
    solvable frame from the previous frame's pose (``seed``, frame
    ``seed_frame``), stopping at the first frame that needs the all-candidate
    start (returned; ``n`` if none). ``seed_out`` gets the last accepted pose
    and ``[frame]`` of it (index 6)."""
    n = start.shape[0]
    s_n = o.shape[0]
    k_rows = 2 * s_n + 6
    r = np.zeros(k_rows)
    jac = np.zeros((k_rows, 6))
    r2 = np.zeros(k_rows)
    jac2 = np.zeros((k_rows, 6))
    rb = np.zeros((3, 3))
    rnew = np.zeros((3, 3))
    rexp = np.zeros((3, 3))
    rn = np.zeros((3, 3))
    e = np.zeros((3, 3))
    rd = np.zeros((3, 3))
    eul = np.zeros(3)
    back = np.zeros(s_n, dtype=np.bool_)
    back2 = np.zeros(s_n, dtype=np.bool_)
    jtj = np.zeros((6, 6))
    jtr = np.zeros(6)
    a = np.zeros((6, 6))
    y = np.zeros(6)
    step = np.zeros(6)
    pose = np.zeros(6)
    new = np.zeros(6)
    cur = np.zeros(6)
    for k in range(6):
        cur[k] = seed[k]
    cur_frame = seed_frame
    stop = n
    for f in range(i0, n):
        ok0 = True
        if track:
            if not solvable[f]:
                cur_frame = -(2**62)  # no good pose in this frame: the next one falls back
                continue
            if cur_frame != frame_no[f] - 1:
                stop = f
                break
            for k in range(6):
                pose[k] = cur[k] if free[k] else start[f, k]
        else:
            for k in range(6):
                pose[k] = start[f, k]
        for k in range(6):
            if not math.isfinite(pose[k]):
                ok0 = False
        if not ok0:
            for k in range(6):
                pose[k] = nominal[k]
        rot_from_euler(pose[3] * _DEG, pose[4] * _DEG, pose[5] * _DEG, rb)
        chi2 = _evaluate(
            pose,
            rb,
            r_m,
            t_m,
            o,
            d,
            uv[f],
            mask[f],
            inv_sig,
            prior_mean,
            prior_isig,
            r,
            jac,
            e,
            rd,
            back,
        )
        lam = 1e-9
        it = 0
        active = ok0 and math.isfinite(chi2)
        while active and it < max_iter:
            _normal(jac, r, jtj, jtr)
            for k in range(6):
                if not free[k]:
                    for j in range(6):
                        jtj[k, j] = 0.0
                        jtj[j, k] = 0.0
                    jtj[k, k] = 1.0
                    jtr[k] = 0.0
            for i in range(6):
                for j in range(6):
                    a[i, j] = jtj[i, j]
                a[i, i] += lam * max(jtj[i, i], 1e-30)
                y[i] = -jtr[i]
            solve6(a, y, step)
            for k in range(3):
                new[k] = pose[k] + step[k]
            _euler_rate(pose[4] * _DEG, pose[5] * _DEG, e)
            w0 = e[0, 0] * step[3] + e[0, 1] * step[4] + e[0, 2] * step[5]
            w1 = e[1, 0] * step[3] + e[1, 1] * step[4] + e[1, 2] * step[5]
            w2 = e[2, 0] * step[3] + e[2, 1] * step[4] + e[2, 2] * step[5]
            so3_exp(w0, w1, w2, rexp)
            mat3(rexp, rb, rn)
            euler_from_rot(rn, eul)
            for k in range(3):
                new[3 + k] = eul[k] / _DEG
            refix = False
            for k in range(3, 6):
                if not free[k]:
                    new[k] = pose[k]
                    refix = True
            if refix:
                rot_from_euler(new[3] * _DEG, new[4] * _DEG, new[5] * _DEG, rnew)
            else:
                for i in range(3):
                    for j in range(3):
                        rnew[i, j] = rn[i, j]
            chi2_new = _evaluate(
                new,
                rnew,
                r_m,
                t_m,
                o,
                d,
                uv[f],
                mask[f],
                inv_sig,
                prior_mean,
                prior_isig,
                r2,
                jac2,
                e,
                rd,
                back2,
            )
            chi2_old = chi2
            decrement = 0.0
            for i in range(6):
                for j in range(6):
                    decrement += step[i] * jtj[i, j] * step[j]
            if chi2_new <= chi2:
                for k in range(6):
                    pose[k] = new[k]
                for i in range(3):
                    for j in range(3):
                        rb[i, j] = rnew[i, j]
                for i in range(k_rows):
                    r[i] = r2[i]
                    for j in range(6):
                        jac[i, j] = jac2[i, j]
                for i in range(s_n):
                    back[i] = back2[i]
                chi2 = chi2_new
                lam = max(lam / 3.0, 1e-9)
                better = True
            else:
                lam *= 4.0
                better = False
            it += 1
            small = decrement < 1e-8
            flat = abs(chi2_new - chi2_old) <= 1e-8 * (1.0 + chi2_old)
            if small or flat or ((not better) and lam >= 1e12):
                active = False
        for k in range(6):
            pose_out[f, k] = pose[k] if ok0 else np.nan
        chi2_out[f] = chi2 if ok0 else np.inf
        _normal(jac, r, jtj, jtr)
        for i in range(6):
            for j in range(6):
                jtj_out[f, i, j] = jtj[i, j]
        iters_out[f] = it
        # predicted spots at the solution, from the whitened residuals
        for s in range(s_n):
            if mask[f, s] and ok0 and math.isfinite(chi2):
                pu = uv[f, s, 0] + r[2 * s] / inv_sig[s]
                pv = uv[f, s, 1] + r[2 * s + 1] / inv_sig[s]
                uv_out[f, s, 0] = pu
                uv_out[f, s, 1] = pv
                inside_out[f, s] = (not back[s]) and abs(pu) <= half[s, 0] and abs(pv) <= half[s, 1]
            else:
                uv_out[f, s, 0] = np.nan
                uv_out[f, s, 1] = np.nan
                inside_out[f, s] = False
        if track:
            good = ok0 and chi2 <= chi2_max[f]
            for k in range(6):
                dk = pose[k] - start[f, k]
                if k >= 3:
                    dk = (dk + 180.0) % 360.0 - 180.0
                if not abs(dk) <= (range_mm if k < 3 else range_deg):
                    good = False
            if not good:
                stop = f
                break
            for k in range(6):
                cur[k] = pose[k]
            cur_frame = frame_no[f]
    for k in range(6):
        seed_out[k] = cur[k]
    seed_out[6] = cur_frame
    return stop


_GEOMETRY: dict = {}


def _slot_geometry(layout, sd, sb):
    """Contiguous per-slot arrays of a layout, cached (the monitoring loop calls
    the solver with the same slots frame after frame)."""
    key = (id(layout), sd.tobytes(), sb.tobytes())
    geo = _GEOMETRY.get(key)
    if geo is None or geo[6] is not layout:
        r_m, t_m = layout._mount_rt()
        geo = (
            np.ascontiguousarray(r_m[sd]),
            np.ascontiguousarray(t_m[sd]),
            np.ascontiguousarray(layout.origins_mm[sb]),
            np.ascontiguousarray(layout.directions[sb]),
            np.ascontiguousarray(layout.half_size_mm[sd]),
            np.ascontiguousarray(layout.body_nominal),
            layout,
        )
        if len(_GEOMETRY) > 64:
            _GEOMETRY.clear()
        _GEOMETRY[key] = geo
    return geo


def _run(problem, out, tracking, clean=False):
    layout, sd, sb, uv, w_mask, sigma, start, free, prior_mean, prior_isig, max_iter = problem
    geo = _slot_geometry(layout, sd, sb)
    pose, chi2, jtj, iters, pred, inside = out
    return _lm_frames(
        geo[0],
        geo[1],
        geo[2],
        geo[3],
        uv if clean else np.nan_to_num(uv),
        np.ascontiguousarray(w_mask),
        1.0 / sigma,
        np.ascontiguousarray(start, dtype=float),
        np.ascontiguousarray(free),
        np.asarray(prior_mean, dtype=float),
        np.asarray(prior_isig, dtype=float),
        int(max_iter),
        geo[5],
        pose,
        chi2,
        jtj,
        iters,
        pred,
        geo[4],
        inside,
        *tracking,
    )


_NO_TRACK = (
    False,
    0,
    np.zeros(1, dtype=np.int64),
    np.zeros(6),
    0,
    np.zeros(1),
    np.zeros(1, dtype=np.bool_),
    0.0,
    0.0,
    np.zeros(7),
)


def _outputs(n, s_n):
    return (
        np.full((n, 6), np.nan),
        np.full(n, np.nan),
        np.zeros((n, 6, 6)),
        np.zeros(n, dtype=np.int64),
        np.full((n, s_n, 2), np.nan),
        np.zeros((n, s_n), dtype=bool),
    )


def lm(problem, *, want_pred: bool = False):
    """:func:`.lm.lm_numpy` compiled: the same :class:`.lm.LmProblem` in, the
    fields of :class:`.lm.LmSolution` out (a tuple, ``uv_mm``/``inside`` None
    unless ``want_pred``)."""
    out = _outputs(problem.start.shape[0], problem.slot_det.size)
    _run(problem, out, _NO_TRACK)
    pose, chi2, jtj, iters, pred, inside = out
    if want_pred:
        return pose, chi2, jtj, iters, pred, inside
    return pose, chi2, jtj, iters, None, None


def track(problem, out, i0, frame_no, seed, seed_frame, chi2_max, solvable, search_range):
    """Tracking LM (:class:`.lm.Tracker`): frames ``i0..`` each from the previous
    accepted pose; fills ``out`` (pose, chi2, jtj, iterations, predicted spots,
    inside) and returns ``(stop, seed, seed_frame)``. ``problem.uv_mm`` must
    have no NaN (zeros where not masked)."""
    seed_out = np.zeros(7)
    stop = _run(
        problem,
        out,
        (
            True,
            int(i0),
            frame_no,
            np.asarray(seed, dtype=float),
            int(seed_frame),
            chi2_max,
            solvable,
            float(search_range[0]),
            float(search_range[1]),
            seed_out,
        ),
        clean=True,
    )
    return int(stop), seed_out[:6].copy(), int(seed_out[6])


@_jit
def _inv_frames(a, out):
    """Inverse of each (k, k) matrix by LU with partial pivoting (LAPACK's gesv
    algorithm); inf where a pivot is exactly zero (singular)."""
    n, k = a.shape[0], a.shape[1]
    lu = np.zeros((k, k))
    piv = np.zeros(k, dtype=np.int64)
    col = np.zeros(k)
    for f in range(n):
        for i in range(k):
            for j in range(k):
                lu[i, j] = a[f, i, j]
        singular = False
        for c in range(k):
            p = c
            for i in range(c + 1, k):
                if abs(lu[i, c]) > abs(lu[p, c]):
                    p = i
            piv[c] = p
            if p != c:
                for j in range(k):
                    lu[c, j], lu[p, j] = lu[p, j], lu[c, j]
            if lu[c, c] == 0.0 or not math.isfinite(lu[c, c]):
                singular = True
                break
            for i in range(c + 1, k):
                lu[i, c] /= lu[c, c]
                m = lu[i, c]
                if m != 0.0:
                    for j in range(c + 1, k):
                        lu[i, j] -= m * lu[c, j]
        if singular:
            for i in range(k):
                for j in range(k):
                    out[f, i, j] = np.inf
            continue
        for e in range(k):
            for i in range(k):
                col[i] = 1.0 if i == e else 0.0
            for c in range(k):  # the row swaps, in order
                p = piv[c]
                if p != c:
                    col[c], col[p] = col[p], col[c]
            for i in range(k):  # L y = P e
                acc = col[i]
                for j in range(i):
                    acc -= lu[i, j] * col[j]
                col[i] = acc
            for i in range(k - 1, -1, -1):  # U x = y
                acc = col[i]
                for j in range(i + 1, k):
                    acc -= lu[i, j] * col[j]
                col[i] = acc / lu[i, i]
            for i in range(k):
                out[f, i, e] = col[i]


def inverse(a):
    """Inverse of each matrix of ``a`` (N, k, k); inf for an exactly singular one."""
    a = np.ascontiguousarray(a, dtype=float)
    out = np.empty_like(a)
    _inv_frames(a, out)
    return out
