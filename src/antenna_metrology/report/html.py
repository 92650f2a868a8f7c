"""Self-contained HTML reports: run metadata, tables, figures and data issues (issue 15 item 6).

Every chain's report is one file with nothing fetched from elsewhere (figures are
embedded PNG), opening with what produced it: the package version, the
configuration file and its SHA-256, the date (UTC) and the command. Numbers go
through :mod:`antenna_metrology.units`.

    meta = run_metadata(config_path="lab.toml")
    page = Page("Subreflector pose", meta)
    page.table(["DOF", "RMS"], [["x", "0.3005 µm"]])
    page.figure(fig, "pose errors")
    page.issues([{"t_s": 1.5, "kind": "gap", "detail": "..."}])
    page.write("report.html")
"""

from __future__ import annotations

import base64
import datetime as _dt
import hashlib
import html
import io
import platform
import shlex
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..results import Result

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["Page", "RunMetadata", "run_metadata"]

_CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:1.5em auto;max-width:70em;
color:#222;line-height:1.4}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.15em;margin-top:1.6em;
border-bottom:1px solid #ccc}
table{border-collapse:collapse;margin:.6em 0}th,td{border:1px solid #bbb;padding:.2em .6em;
text-align:left;vertical-align:top}th{background:#f0f0f0}td.num{text-align:right;
font-variant-numeric:tabular-nums;white-space:nowrap}
table.meta td:first-child{font-weight:600;background:#fafafa}
figure{margin:1em 0}figcaption{font-size:.9em;color:#555}img{max-width:100%}
.none{color:#2a7a2a}.warn{color:#a15c00}p.note{font-size:.9em;color:#555}
"""


@dataclass(frozen=True)
class RunMetadata(Result):
    """What produced a report: enough to reproduce it.

    Attributes
    ----------
    version : str
        ``antenna_metrology.__version__``.
    created_utc : str
        ISO 8601 date and time (UTC, seconds).
    command : str
        The command line (shell-quoted ``sys.argv`` unless given).
    config_file : str or None
        The configuration file, as given.
    config_sha256 : str or None
        SHA-256 of its bytes (None without a file, or when it cannot be read).
    python : str
        Python version.
    parameters : dict
        Run parameters worth stating (seed, frames, rates ...), name -> value.
    """

    version: str
    created_utc: str
    command: str
    config_file: str | None = None
    config_sha256: str | None = None
    python: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)

    def rows(self) -> list[tuple[str, str]]:
        """(label, text) rows for the metadata table.

        Returns
        -------
        list of (str, str)
        """
        out = [
            ("antenna-metrology", self.version),
            ("created (UTC)", self.created_utc),
            ("command", self.command),
        ]
        if self.config_file is not None:
            out.append(("configuration", self.config_file))
            out.append(("configuration SHA-256", self.config_sha256 or "(unreadable)"))
        out.extend((str(k), str(v)) for k, v in self.parameters.items())
        out.append(("Python", self.python))
        return out


def run_metadata(
    config_path: str | Path | None = None,
    *,
    command: Sequence[str] | str | None = None,
    parameters: Mapping[str, Any] | None = None,
    now: _dt.datetime | None = None,
) -> RunMetadata:
    """The metadata of this run.

    Parameters
    ----------
    config_path : str or Path, optional
        The configuration file used (hashed with SHA-256).
    command : sequence of str or str, optional
        The command line; default ``sys.argv`` with the program's base name.
    parameters : mapping, optional
        Run parameters to state.
    now : datetime, optional
        The creation time (default: now, UTC); for reproducible tests.

    Returns
    -------
    RunMetadata
    """
    from .. import __version__

    if command is None:
        argv = list(sys.argv)
        if argv:
            argv[0] = Path(argv[0]).name
        command = argv
    text = command if isinstance(command, str) else shlex.join(str(a) for a in command)
    digest = None
    if config_path is not None:
        try:
            digest = hashlib.sha256(Path(config_path).read_bytes()).hexdigest()
        except OSError:
            digest = None
    t = now if now is not None else _dt.datetime.now(_dt.UTC)
    return RunMetadata(
        version=__version__,
        created_utc=t.astimezone(_dt.UTC).replace(microsecond=0).isoformat(),
        command=text,
        config_file=None if config_path is None else str(config_path),
        config_sha256=digest,
        python=platform.python_version(),
        parameters=dict(parameters or {}),
    )


def _esc(v: Any) -> str:
    return html.escape(str(v), quote=True)


def _looks_numeric(text: str) -> bool:
    head = text.split(" ", 1)[0].lstrip("+-±")
    return bool(head) and (head[0].isdigit() or head in {"nan", "inf"})


class Page:
    """One self-contained HTML report, built section by section.

    Parameters
    ----------
    title : str
        Page title and heading.
    metadata : RunMetadata
        Shown first, as a table.
    """

    def __init__(self, title: str, metadata: RunMetadata) -> None:
        self.title = title
        self.metadata = metadata
        self._parts: list[str] = []

    def heading(self, text: str) -> Page:
        """Start a section.

        Parameters
        ----------
        text : str

        Returns
        -------
        Page
            ``self``, to chain calls.
        """
        self._parts.append(f"<h2>{_esc(text)}</h2>")
        return self

    def paragraph(self, text: str, *, note: bool = False) -> Page:
        """A paragraph of plain text (escaped).

        Parameters
        ----------
        text : str
        note : bool
            Smaller, grey (an explanation rather than a result).

        Returns
        -------
        Page
        """
        cls = ' class="note"' if note else ""
        self._parts.append(f"<p{cls}>{_esc(text)}</p>")
        return self

    def table(self, headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> Page:
        """A table; cells are shown as given (format numbers with :mod:`..units` first).

        Parameters
        ----------
        headers : sequence of str
        rows : iterable of sequence
            Each as long as ``headers``.

        Returns
        -------
        Page

        Raises
        ------
        ValueError
            A row whose length differs from the headers'.
        """
        head = "".join(f"<th>{_esc(h)}</th>" for h in headers)
        body = []
        for i, row in enumerate(rows):
            if len(row) != len(headers):
                raise ValueError(
                    f"table row {i}: expected {len(headers)} cells, received {len(row)}"
                )
            cells = []
            for c in row:
                t = str(c)
                cls = ' class="num"' if _looks_numeric(t) else ""
                cells.append(f"<td{cls}>{_esc(t)}</td>")
            body.append("<tr>" + "".join(cells) + "</tr>")
        self._parts.append(f"<table><tr>{head}</tr>{''.join(body)}</table>")
        return self

    def figure(self, fig: Figure, caption: str = "", *, dpi: int = 90) -> Page:
        """A matplotlib figure embedded as PNG (the figure is closed afterwards).

        Parameters
        ----------
        fig : matplotlib.figure.Figure
        caption : str
        dpi : int

        Returns
        -------
        Page
        """
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        data = base64.b64encode(buf.getvalue()).decode("ascii")
        cap = f"<figcaption>{_esc(caption)}</figcaption>" if caption else ""
        alt = _esc(caption or "figure")
        self._parts.append(
            f'<figure><img alt="{alt}" src="data:image/png;base64,{data}">{cap}</figure>'
        )
        return self

    def issues(
        self,
        issues: Sequence[Mapping[str, Any]],
        *,
        columns: Sequence[tuple[str, str]] = (("t_s", "time (s)"), ("kind", "kind")),
        detail: str = "detail",
        limit: int = 200,
    ) -> Page:
        """The data issues as a table (time, kind, detail), or "None found".

        Parameters
        ----------
        issues : sequence of mapping
            One dict per issue.
        columns : sequence of (key, header)
            Columns shown before the detail; missing keys show as empty cells.
        detail : str
            The key of the free-text column (last).
        limit : int
            Rows shown; the rest are counted in a line below the table.

        Returns
        -------
        Page
        """
        self.heading("Data issues")
        if not issues:
            self._parts.append('<p class="none">None found.</p>')
            return self
        headers = [h for _, h in columns] + [detail]
        rows = []
        for d in list(issues)[:limit]:
            cells = []
            for k, _ in columns:
                v = d.get(k)
                cells.append("" if v is None else (f"{v:.6g}" if isinstance(v, float) else v))
            cells.append(d.get(detail, ""))
            rows.append(cells)
        self.table(headers, rows)
        if len(issues) > limit:
            self.paragraph(f"... {len(issues) - limit} more (see the --json output)", note=True)
        return self

    def html(self) -> str:
        """The whole page.

        Returns
        -------
        str
        """
        meta = "".join(
            f"<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>" for k, v in self.metadata.rows()
        )
        return (
            "<!doctype html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>{_esc(self.title)}</title><style>{_CSS}</style></head><body>"
            f"<h1>{_esc(self.title)}</h1><table class='meta'>{meta}</table>"
            + "".join(self._parts)
            + "</body></html>"
        )

    def write(self, path: str | Path) -> Path:
        """Write the page atomically (:func:`antenna_metrology.io.tables.atomic_write`).

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        Path
        """
        from ..io.tables import atomic_write

        text = self.html()
        return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))
