"""Configuration: typed models, loading, and the bundled example set-ups."""

from __future__ import annotations

from .examples import EXAMPLES, example_text, write_examples
from .loader import load_config, load_example, parse_config
from .models import MetrologyConfig

__all__ = [
    "EXAMPLES",
    "MetrologyConfig",
    "example_text",
    "load_config",
    "load_example",
    "parse_config",
    "write_examples",
]
