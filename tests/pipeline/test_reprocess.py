"""antmet reprocess: the same rows on 0, 1 and 2 Dask workers; against a whole-run solve."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest

import antenna_metrology as am
from antenna_metrology import psd
from antenna_metrology.frames import compose
from antenna_metrology.io import POSES, SPOTS
from antenna_metrology.io.archive import import_table
from antenna_metrology.io.tables import read_table, write_table
from antenna_metrology.pipeline.reprocess import partitions, reprocess

T0 = dt.datetime(2026, 12, 12, 21, 59, 57, tzinfo=dt.UTC).timestamp()


@pytest.fixture(scope="module")
def night(tmp_path_factory):
    """60 frames at 10 Hz across 22:00 UTC: two hour partitions, and the same as one file."""
    tmp = tmp_path_factory.mktemp("night")
    from antenna_metrology.config.examples import example_text

    cfg_path = tmp / "telescope-110m.toml"
    cfg_path.write_text(example_text("telescope-110m"))
    layout = psd.Layout.from_config(am.load_example("telescope-110m").psd)
    n = 60
    rng = np.random.default_rng(2)
    drift = np.cumsum(rng.normal(scale=[0.02, 0.02, 0.01, 2e-4, 2e-4, 1e-4], size=(n, 6)), axis=0)
    truth = compose(layout.body_nominal, drift)
    spots = psd.simulate_spots(layout, truth, T0 + np.arange(n) * 0.1, seed=3)
    whole = tmp / "spots.parquet"
    write_table(whole, SPOTS, spots)
    arch = tmp / "archive"
    import_table(arch, "spots", read_table(whole, SPOTS))
    return cfg_path, arch, whole, tmp


def test_partitions_are_the_hours(night):
    _, arch, _, _ = night
    parts = partitions(arch, "spots", since_s=None, until_s=None)
    assert [dt.datetime.fromtimestamp(p.start_s, dt.UTC).hour for p in parts] == [21, 22]
    assert partitions(arch, "spots", since_s=T0 + 10, until_s=None)[0].start_s == parts[1].start_s


def test_same_rows_in_process_and_on_a_local_cluster(night):
    cfg, arch, _, tmp = night
    here = reprocess(arch, cfg, "psd", tmp / "here.parquet", workers=0)
    dask = reprocess(arch, cfg, "psd", tmp / "dask.parquet", workers=2)
    assert here.partitions == dask.partitions == 2 and here.rows == dask.rows == 60
    a, b = read_table(tmp / "here.parquet", POSES), read_table(tmp / "dask.parquet", POSES)
    for k in a.columns:
        if a[k].dtype.kind == "f":
            assert np.array_equal(a[k], b[k], equal_nan=True), k
        else:
            assert np.array_equal(a[k], b[k]), k


def test_against_the_whole_run(night):
    """The second hour's first frame starts from the rigid candidates instead of the
    previous frame: the same minimum, to the solver's convergence (<< sigma)."""
    cfg, arch, whole, tmp = night
    reprocess(arch, cfg, "psd", tmp / "r.parquet", workers=0)
    r = read_table(tmp / "r.parquet", POSES)
    layout = psd.Layout.from_config(am.load_example("telescope-110m").psd)
    frames = psd.SpotFrames.from_columns(layout, read_table(whole, SPOTS).columns)
    ref = psd.PoseProcessor(layout, method="ml", init="track").process_all(frames).columns()
    assert list(r["status"]) == list(ref["status"])
    for name in ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg"):
        diff = np.abs(r[name] - ref[name]) / ref["s" + name]
        assert np.nanmax(diff) < 1e-3, name


def test_refusals(night, tmp_path):
    cfg, arch, _, _ = night
    from antenna_metrology.errors import InputError

    with pytest.raises(InputError, match="unknown chain"):
        reprocess(arch, cfg, "optics", tmp_path / "x.csv")
    with pytest.raises(InputError, match="no spots partitions in the range"):
        reprocess(arch, cfg, "psd", tmp_path / "x.csv", since=T0 + 7200, workers=0)
    with pytest.raises(InputError, match="no such archive"):
        reprocess(tmp_path / "none", cfg, "psd", tmp_path / "x.csv")
