"""Commented example configurations, written out by ``antmet twin init``."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ...errors import InputError

__all__ = ["EXAMPLES", "example_text", "write_examples"]

#: name -> one-line description; the file is ``<name>.toml`` in this package.
EXAMPLES: dict[str, str] = {
    "seed-psd-table2": "PSD simulation of Lin et al. 2022, Table 2 (three beams, 6.05 m)",
    "seed-psd-experiment": "PSD 41-position experiment, beams of Lin et al. 2022, Eq. 18-20",
    "seed-fbg-lab": "Four-leg FBG lab model of Zhao et al. 2019 (Table 1 placement)",
    "seed-hexapod-lab": "A lab-scale Stewart platform for the seed's Appendix A",
    "seed-elevation-lab": "Elevation test platform of Xu et al. 2023 (198:38 gears)",
    "seed-lab-compensation": "The FBG lab model with the lab hexapod (closed-loop twin)",
    "telescope-110m": "A telescope-scale set-up (110 m class): all four sections",
}


def example_text(name: str) -> str:
    """The TOML text of one example."""
    if name not in EXAMPLES:
        raise InputError(f"unknown example {name!r}; expected one of {sorted(EXAMPLES)}")
    return resources.files(__name__).joinpath(f"{name}.toml").read_text(encoding="utf-8")


def write_examples(directory: str | Path, *, overwrite: bool = False) -> list[Path]:
    """Write every example into ``directory`` (created if needed).

    An existing file is not overwritten unless ``overwrite``; returns the paths
    written. Raises ``FileExistsError`` naming the first file in the way.
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    targets = [d / f"{name}.toml" for name in EXAMPLES]
    if not overwrite:
        for t in targets:
            if t.exists():
                raise FileExistsError(f"{t}: exists already (use --force to overwrite)")
    for name, t in zip(EXAMPLES, targets, strict=True):
        t.write_text(example_text(name), encoding="utf-8")
    return targets
