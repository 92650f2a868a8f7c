"""report.html: the self-contained report page (issue 15 item 6)."""

from __future__ import annotations

import datetime as dt
import hashlib
import re

import pytest

pytest.importorskip("matplotlib")

from antenna_metrology.report.html import Page, run_metadata


def test_metadata_names_version_config_hash_date_and_command(tmp_path):
    cfg = tmp_path / "lab.toml"
    cfg.write_bytes(b"[psd]\n")
    meta = run_metadata(
        cfg,
        command=["antmet", "psd", "solve", "my file.csv"],
        parameters={"seed": 3},
        now=dt.datetime(2026, 12, 13, 6, 0, 1, 500, tzinfo=dt.UTC),
    )
    import antenna_metrology

    assert meta.version == antenna_metrology.__version__
    # the hash of the bytes, computed independently here
    assert meta.config_sha256 == hashlib.sha256(b"[psd]\n").hexdigest()
    assert meta.created_utc == "2026-12-13T06:00:01+00:00"
    assert meta.command == "antmet psd solve 'my file.csv'"  # shell-quoted: can be re-run
    rows = dict(meta.rows())
    assert rows["seed"] == "3" and rows["configuration"] == str(cfg)
    assert run_metadata(tmp_path / "missing.toml").config_sha256 is None


def test_page_is_self_contained_escaped_and_atomic(tmp_path):
    from matplotlib.figure import Figure

    fig = Figure()
    fig.add_subplot().plot([0, 1], [0, 1])
    page = Page("Pose <errors>", run_metadata(command="antmet x"))
    page.heading("Results").table(["DOF", "RMS"], [["x", "0.3005 µm"], ["<b>", "n/a"]])
    page.figure(fig, "errors against time")
    page.issues([{"t_s": 1.25, "kind": "gap", "detail": "2 samples"}] * 3, limit=2)
    out = page.write(tmp_path / "r.html")
    text = out.read_text(encoding="utf-8")
    assert "<title>Pose &lt;errors&gt;</title>" in text
    assert "&lt;b&gt;" in text and "<b>" not in text
    assert '<td class="num">0.3005 µm</td>' in text
    # nothing fetched from elsewhere: no src/href to http(s) or to a file
    assert not re.search(r"""(src|href)=["'](?!data:)""", text)
    assert text.count("data:image/png;base64,") == 1
    assert text.count("<td>gap</td>") == 2 and "... 1 more" in text
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]  # no temporary left


def test_no_issues_says_so_and_bad_rows_are_refused():
    page = Page("t", run_metadata(command="x")).issues([])
    assert "None found." in page.html()
    with pytest.raises(ValueError, match="expected 2 cells, received 1"):
        Page("t", run_metadata(command="x")).table(["a", "b"], [["1"]])
