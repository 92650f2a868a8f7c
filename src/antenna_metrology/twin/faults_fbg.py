"""The FBG chain's fault matrix: grating faults injected into the twin (docs/faults.md).

The seed lab (``seed-fbg-lab``) at a steady pitch of 45 deg, ``samples`` readings
per trial with 1 pm wavelength and 0.1 K thermometer noise, solved as a user
would (:func:`~antenna_metrology.fbg.solve_readings`: screening, thermal
compensation, per-leg chi2 with leave-one-out and the run chi2). Each trial
injects one fault on one grating (chosen at random) of the middle sample
(spike), from the first sample on (bias) or from the middle sample on (stuck,
step, drift, lost), or on one leg's thermometer. A faulty sample is *detected*
when its grating's sample is flagged (``spike``, ``step``, ``lost``...), the
grating is excluded, or its leg is not ``ok`` while no healthy grating was
excluded in its place (a wrongly excluded grating is a failure: the estimate
keeps the fault). For a wrong thermometer the leg must be refused with no
grating excluded. Its *effect* is what the fault would do to the
rigid pose had it gone unflagged: the linear chain's change of the pose, in
units of the pose's reported one-sigma (largest component); for a thermometer,
the solve without chi2 test, faulty minus clean.

With the Table 1 layout (six gratings per leg, no redundancy) the end-load fit
is exact: a stuck, drifting or offset grating leaves no residual, so only what
the time screening sees (spikes, the first sample of a step) and lost peaks are
detectable; the rows ``*-no-redundancy`` show it.
"""

from __future__ import annotations

import numpy as np

from ..fbg import (
    PlatformModel,
    SensorModel,
    StructureModel,
    propagate_noise,
    simulate_readings,
    solve_readings,
    solve_structure,
    strains_from_wavelengths,
    temperature_histories,
)
from .faults import SIGNIFICANT_SIGMA, FaultCase
from .fbg_validation import seed_fbg

__all__ = ["fault_matrix"]

# bias last: the other classes keep their seeds (seed + index) and trials
_FAULTS = ("spike", "step", "stuck", "drift", "lost", "temperature", "bias")
_DESCRIPTION = {
    "spike": "one sample of one grating off by 20 to 400 pm",
    "step": "one grating offset by 20 to 400 pm from mid-series on (a debond / slip)",
    "bias": "one grating offset by 10 to 60 pm from the first sample on (a wrong reference "
    "wavelength / calibration bias)",
    "stuck": "one grating frozen at its reading from 10 deg earlier (-100 to -200 pm)",
    "drift": "one grating drifting 5 to 40 pm per sample from mid-series on",
    "lost": "one grating's peak lost (NaN) from mid-series on",
    "temperature": "one leg's thermometer reading 2 to 10 K wrong from mid-series on",
}


def _run(fbg, fault: str, trials: int, seed: int, samples: int) -> FaultCase:
    rng = np.random.default_rng(seed)
    structure = StructureModel.from_config(fbg)
    sensors = SensorModel.from_config(fbg)
    model = PlatformModel.from_config(fbg)
    truth = solve_structure(structure, [45.0])
    noise = propagate_noise(sensors, model)
    g = model.linear_operator()  # (6, m): pose per strain
    k = 1 - sensors.photoelastic_pe
    names = model.sensor_names
    lam0 = {s.name: s.wavelength_ref_nm for s in sensors.strain}
    faulty_n = detected_n = sig_n = sig_det = identified_n = wrong_n = 0
    worst = None
    clean_flags = clean_n = 0
    for _ in range(trials):
        sim = simulate_readings(
            structure,
            sensors,
            [45.0],
            wavelength_noise_pm=1.0,
            temperature_noise_k=0.1,
            repeats=samples,
            seed=int(rng.integers(1 << 31)),
            truth=truth,
        )
        w = {c: np.array(v, copy=True) for c, v in sim.wavelengths.items()}
        tt = {c: np.array(v, copy=True) for c, v in sim.temperatures.items()}
        mid = samples // 2
        if fault == "clean":
            res = solve_readings(sensors, model, w, tt, sim.elevations, noise=noise)
            ss = strains_from_wavelengths(
                sensors,
                w["t_s"],
                w["sensor"],
                w["wavelength_nm"],
                temperatures=temperature_histories(tt["t_s"], tt["sensor"], tt["temperature_c"]),
            )
            flagged_t = set(ss.t_s[ss.status != "ok"].tolist())
            clean_n += res.n_frames
            clean_flags += int(
                sum(
                    bool((res.leg_status[f] != "ok").any()) or res.t_s[f] in flagged_t
                    for f in range(res.n_frames)
                )
            )
            continue
        if fault == "temperature":
            leg = int(rng.integers(len(model.legs)))
            tname = next(
                s.temperature_sensor
                for s in sensors.strain
                if s.name == model.legs[leg].sensor_names[0]
            )
            size = rng.uniform(2.0, 10.0) * rng.choice([-1, 1])
            sel = (tt["sensor"] == tname) & (tt["t_s"] >= mid)
            tt["temperature_c"][sel] += size
            d_eps = None  # the effect: the unscreened solve's change (below)
            sensor = None
        else:
            i = int(rng.integers(len(names)))
            sensor = names[i]
            sel = np.flatnonzero(w["sensor"] == sensor)
            t_sel = w["t_s"][sel]
            if fault == "spike":
                size = rng.uniform(20.0, 400.0) * rng.choice([-1, 1])
                hit = sel[t_sel == mid]
                w["wavelength_nm"][hit] += size * 1e-3
            elif fault == "step":
                size = rng.uniform(20.0, 400.0) * rng.choice([-1, 1])
                hit = sel[t_sel >= mid]
                w["wavelength_nm"][hit] += size * 1e-3
            elif fault == "bias":
                size = rng.uniform(10.0, 60.0) * rng.choice([-1, 1])
                w["wavelength_nm"][sel] += size * 1e-3
            elif fault == "stuck":
                size = -rng.uniform(100.0, 200.0)
                hit = sel[t_sel >= mid]
                w["wavelength_nm"][hit] = w["wavelength_nm"][sel[t_sel == mid]] + size * 1e-3
            elif fault == "drift":
                rate = rng.uniform(5.0, 40.0) * rng.choice([-1, 1])
                hit = sel[t_sel >= mid]
                w["wavelength_nm"][hit] += rate * 1e-3 * (w["t_s"][hit] - mid + 1)
                size = rate
            elif fault == "lost":
                hit = sel[t_sel >= mid]
                w["wavelength_nm"][hit] = np.nan
                size = 0.0
            d_eps = np.zeros(len(names))
            d_eps[i] = size * 1e-3 / (lam0[sensor] * k)
        res = solve_readings(sensors, model, w, tt, sim.elevations, noise=noise)
        ss = strains_from_wavelengths(
            sensors,
            w["t_s"],
            w["sensor"],
            w["wavelength_nm"],
            temperatures=temperature_histories(tt["t_s"], tt["sensor"], tt["temperature_c"]),
        )
        sigma = res.platform_displacement_sigma
        if fault == "temperature":
            # had it gone unflagged: the pose without any chi2 test, faulty minus clean
            raw = [
                solve_readings(sensors, model, w, x, sim.elevations, noise=None)
                for x in (tt, sim.temperatures)
            ]
            d_pose = raw[0].platform_displacement - raw[1].platform_displacement
        frames = {
            "spike": [mid],
            "bias": range(res.n_frames),
        }.get(fault, np.flatnonzero(res.t_s >= mid))
        for f in frames:
            if fault == "drift":
                d_f = g @ (d_eps * (res.t_s[f] - mid + 1))
            elif fault == "temperature":
                d_f = d_pose[f]
            elif fault != "lost":
                d_f = g @ d_eps
            s_f = np.nanmax([sigma[f], noise.platform_displacement_sigma], axis=0)
            effect = np.inf if fault == "lost" else float(np.nanmax(np.abs(d_f) / s_f))
            flagged = bool((res.leg_status[f] != "ok").any())
            if sensor is not None:
                row = (ss.sensor == sensor) & (ss.t_s == res.t_s[f])
                sample_flagged = bool((ss.status[row] != "ok").any())
                ident = sensor in res.excluded_sensor[f].tolist()
                identified_n += ident
                wrong = bool(res.excluded_sensor[f].any()) and not ident
                wrong_n += wrong
                # a healthy grating excluded while the faulty one is kept is a failure
                flagged = sample_flagged or ident or (flagged and not wrong)
            else:
                # a wrong thermometer: the leg must be refused, never a grating excluded
                wrong = bool(res.excluded_sensor[f, leg])
                wrong_n += wrong
                identified_n += tname in res.suspect_sensor[f, leg].split()
                flagged = bool(res.leg_status[f, leg] != "ok") and not wrong
            faulty_n += 1
            detected_n += flagged
            if effect > SIGNIFICANT_SIGMA:
                sig_n += 1
                sig_det += flagged
            if not flagged:
                worst = effect if worst is None else max(worst, effect)
    redundant = all(leg.redundancy() >= 2 for leg in model.legs)
    name = fault if redundant else f"{fault}-no-redundancy"
    if fault == "clean":
        return FaultCase(
            "fbg",
            name,
            f"no fault: {samples} samples at 45 deg, 1 pm and 0.1 K noise",
            clean_n,
            clean_flags / max(clean_n, 1),
            0,
            None,
            None,
            "false alarms: frames with a leg not ok (chi2 at p = 1e-4 per leg) or a sample flagged",
        )
    how = {
        "spike": "Hampel filter (status spike); with redundancy also the leg chi2",
        "step": "first sample flagged step (kept: a load change looks the same); the leg "
        "chi2 with leave-one-out (degraded, grating excluded) when redundant",
        "stuck": "leg chi2 + leave-one-out (needs redundancy: with six gratings the fit is "
        "exact and a stuck grating is undetectable)",
        "drift": "leg chi2 + leave-one-out (needs redundancy: undetectable with six gratings)",
        "lost": "status lost; the leg degraded (redundant) or unobservable and the pose "
        "degraded from the other legs",
        "bias": "the run chi2 (the per-leg chi2 summed over the run's frames: a persistent "
        "fault's noncentrality grows with the frames) + leave-one-out on the sums; the leg "
        "inconsistent where the gratings' residual signatures are alike",
        "temperature": "leg chi2 with a common-mode candidate in the leave-one-out: the leg "
        "inconsistent with the thermometer in suspect_sensor (a uniform apparent strain is "
        "partly absorbed by the axial mode); a grating excluded for it counts as a failure",
    }[fault]
    if redundant and fault == "temperature":
        how += (
            f"; the thermometer named a suspect in {100 * identified_n / max(faulty_n, 1):.0f} %"
            f", a grating wrongly excluded in {100 * wrong_n / max(faulty_n, 1):.1f} %"
        )
    if redundant and fault in ("step", "bias", "stuck", "drift"):
        how += (
            f"; the faulty grating identified in {100 * identified_n / max(faulty_n, 1):.0f} %, "
            f"another excluded in {100 * wrong_n / max(faulty_n, 1):.1f} %"
        )
    undetectable = (
        "six gratings per leg fit any strain vector exactly (no residual): add redundant "
        "gratings (fbg placement --propose --add-redundant 2)"
        if not redundant and fault in ("step", "bias", "stuck", "drift", "temperature")
        else None
    )
    return FaultCase(
        "fbg",
        name,
        _DESCRIPTION[fault],
        faulty_n,
        detected_n / max(faulty_n, 1),
        sig_n,
        None if sig_n == 0 else sig_det / sig_n,
        worst,
        how,
        undetectable,
    )


def fault_matrix(*, trials: int = 40, seed: int = 0, samples: int = 9) -> list[FaultCase]:
    """Every FBG fault class, with and without redundancy, plus the clean rows.

    Parameters
    ----------
    trials : int
        Seeded trials per fault class (each ``samples`` readings long).
    seed : int
    samples : int
        Readings per trial at a steady 45 deg pitch.

    Returns
    -------
    list of FaultCase
        ``clean``, then each fault with the bundled layout (two redundant
        gratings per leg), then ``clean-no-redundancy`` and each fault with the
        paper's six gratings per leg.
    """
    out = []
    for fbg in (seed_fbg(), seed_fbg(redundant=False)):
        for k, fault in enumerate(("clean", *_FAULTS)):
            out.append(_run(fbg, fault, trials, seed + k, samples))
    return out
