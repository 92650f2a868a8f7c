"""``antmet demo``: the monitor on the digital twin, with one sensor fault half-way.

The monitor (:class:`~.monitor.Monitor`) runs the telescope-110m configuration's
twin (:class:`~antenna_metrology.pipeline.twin_source.TwinSource`, wall clock,
default rates) through the pipeline (:class:`~antenna_metrology.pipeline.chains.Pipeline`)
into a store in a folder, for ``duration_s``; a fault (default: the strain
grating ``leg1-a`` stuck) starts half-way. Then :func:`run_monitor_demo` reads
the store back and sums up, per chain: the samples stored, the solves, the
statuses of the rows, the RMS of estimate - truth beside the mean reported sigma
(the twin's truth), the fault (when injected, when and how it was detected) and
what depended on it.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from pathlib import Path
from typing import Any

from ..frames import POSE_FIELDS

__all__ = ["run_monitor_demo"]

#: per output stream: the chain that produces it
_CHAIN_OF = {
    "psd_poses": "psd",
    "platform_poses": "fbg",
    "subreflector_poses": "fusion",
    "struts": "hexapod",
    "elevation": "encoders",
}
_INPUT_OF = {"psd": "spots", "fbg": "wavelengths", "encoders": "encoders"}


def run_monitor_demo(
    workdir: str | Path,
    *,
    duration_s: float = 30.0,
    seed: int = 1,
    fault: tuple[str, str] | None = ("stuck", "leg1-a"),
    config: str = "telescope-110m",
) -> dict[str, Any]:
    """Run the monitor on the twin and sum up what each chain measured.

    Parameters
    ----------
    workdir : str or Path
        The store (``monitor.db``) is written here.
    duration_s : float
        Length of the run (s of wall time).
    seed : int
        The twin's noise seed.
    fault : (kind, sensor), optional
        Injected at ``duration_s / 2`` until the end (docs/monitor.md, faults); None: none.
    config : str
        A built-in example configuration.

    Returns
    -------
    dict
        ``duration_s``, ``wall_s`` (with the start-up), ``store``, ``batches``,
        ``latency_p50_ms``/``latency_p99_ms``, ``step_cpu_s_per_s`` (the pipeline's
        CPU per second of data), ``chains`` (per chain: ``samples``, ``solves``,
        ``statuses``, ``final_status``, ``rms``, ``mean_sigma`` (per component, mm
        and deg), ``z2_mean``; the PSD's ``crlb_sigma``), ``fault`` (``injected``,
        ``detected``, what it degraded) and ``events`` (counts by kind).
    """
    from ..config import load_example
    from ..pipeline.chains import Pipeline
    from ..pipeline.twin_source import TwinSource
    from .monitor import INPUT_STREAMS, Monitor
    from .store import Store

    t_start = time.time()
    cfg = load_example(config)
    path = Path(workdir) / "monitor.db"
    pipe = Pipeline.from_config(cfg)
    faults = [] if fault is None else [(fault[0], fault[1], duration_s / 2.0, None)]
    twin = TwinSource.from_config(cfg, pipeline=pipe, seed=seed, faults=faults)
    store = Store(path, {**INPUT_STREAMS, **pipe.output_streams})
    mon = Monitor(pipe, [twin], store, duration_s=duration_s)
    summary = asyncio.run(mon.run())
    try:
        doc = _summarise(store, pipe, summary, fault, t_start)
    finally:
        store.close()
    if "psd" in doc["chains"] and cfg.psd is not None:
        # the bound beside the RMS and the reported sigma: the Cramer-Rao bound at the
        # nominal pose (the twin's subreflector moves a few mm about it)
        from ..psd import Layout, crlb

        lay = Layout.from_config(cfg.psd)
        doc["chains"]["psd"]["crlb_sigma"] = [float(v) for v in crlb(lay, lay.body_nominal).sigma]
    doc["store"] = str(path)
    doc["wall_s"] = time.time() - t_start
    return doc


def _summarise(store, pipe, summary, fault, t_start: float) -> dict[str, Any]:
    snap = summary.snapshot or {}
    comp = snap.get("comparison") or {}
    data_s = max(summary.duration_s, 1e-9)
    events = store.events()
    chains: dict[str, Any] = {}
    for stream, chain in _CHAIN_OF.items():
        if stream not in pipe.output_streams or store.count(stream) == 0:
            continue
        rows = store.read(stream)
        st = Counter(rows["status"].tolist())
        inp = _INPUT_OF.get(chain)
        c: dict[str, Any] = {
            "stream": stream,
            "samples": store.count(inp) if inp else None,
            "solves": len(rows["t_s"]),
            "statuses": dict(st),
        }
        if chain == "fusion":
            c["fusion"] = dict(Counter(rows["fusion"].tolist()))
            c["samples"] = None
        if chain == "hexapod":
            c["commands"] = dict(Counter(rows["command"].tolist()))
            c["last_correction_mm"] = [float(rows[f"l{i}_mm"][-1]) for i in range(1, 7)]
        key = {"psd": "psd", "fbg": "platform", "fusion": "subreflector"}.get(chain)
        if key and key in comp:
            c["rms"] = comp[key]["rms"]
            c["mean_sigma"] = comp[key]["mean_sigma"]
            c["z2_mean"] = comp[key]["z2_mean"]
            c["compared"] = comp[key]["n"]
        if chain == "encoders":
            for k in ("elevation_deg", "correction_deg"):
                if k in comp:
                    c[f"{k}_rms"] = comp[k]["rms"][0]
                    c[f"{k}_std"] = comp[k]["std"][0]
                    c[f"{k}_mean_sigma"] = comp[k]["mean_sigma"][0]
            c["correction_note"] = (snap.get("elevation") or {}).get("correction_note")
        c["final_status"] = (snap.get("chains") or {}).get(
            {"fusion": "psd"}.get(chain, chain), None
        )
        if chain == "fusion":
            c["final_status"] = (snap.get("subreflector") or {}).get("status")
        chains[chain] = c
    fault_doc: dict[str, Any] = {}
    starts = [e["t_s"] for e in events if e["kind"] == "start"]
    t_run = starts[-1] if starts else 0.0
    if fault is not None:
        inj = [e for e in events if e["kind"] == "fault-injected"]
        # the detections of this fault (its sensor), apart from others the chains report
        # meanwhile (a robust spot rejection of the PSD is a fault of another sensor)
        det_all = [e for e in events if e["kind"] == "fault-detected"]
        det = [e for e in det_all if (e["detail"] or {}).get("sensor") == fault[1]]
        others = [e for e in det_all if e not in det]
        fault_doc = {
            "run_start_t_s": t_run,
            "kind": fault[0],
            "sensor": fault[1],
            "injected_t_s": inj[0]["t_s"] if inj else None,
            "detected": [
                {"t_s": e["t_s"], "source": e["source"], "detail": e["detail"]} for e in det
            ][:5],
            "other_detections": len(others),
            "status_changes": [
                {"t_s": e["t_s"], "chain": e["source"], **(e["detail"] or {})}
                for e in events
                if e["kind"] == "status" and inj and e["t_s"] >= inj[0]["t_s"] - 1.0
            ],
        }
        if inj:
            t0 = inj[0]["t_s"]
            after: dict[str, Any] = {}
            for stream, chain in _CHAIN_OF.items():
                if stream not in pipe.output_streams or store.count(stream) == 0:
                    continue
                rows = store.read(stream, since_s=t0 + 0.5)
                if len(rows["t_s"]):
                    after[chain] = dict(Counter(rows["status"].tolist()))
            fault_doc["statuses_after"] = after
            plat = store.read("platform_poses", since_s=t0 + 0.5)
            if len(plat["t_s"]):
                fault_doc["excluded_after"] = dict(Counter(plat["excluded"].tolist()))
    return {
        "duration_s": summary.duration_s,
        "batches": summary.batches,
        "stopped_by": summary.stopped_by,
        "readings": summary.readings,
        "outputs": summary.outputs,
        "latency_p50_ms": summary.latency_p50_ms,
        "latency_p99_ms": summary.latency_p99_ms,
        "step_cpu_s_per_s": pipe.step_cpu_s / data_s,
        "chains": chains,
        "fault": fault_doc,
        "events": dict(Counter(e["kind"] for e in events)),
        "pose_fields": list(POSE_FIELDS),
        "final_chains": snap.get("chains"),
        "truth_compared": bool(comp),
        "applied": bool((snap.get("struts") or {}).get("applied", False)),
        "elevation_deg": (snap.get("elevation") or {}).get("elevation_deg"),
    }
