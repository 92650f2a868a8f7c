"""The live path: sources (twin, replay, TCP), time alignment, the chains' processors,
fusion and corrections, between the numeric chains and the monitoring service.

Imports no service, CLI or plotting code (tests/test_architecture.py).
"""

from __future__ import annotations

__all__ = ["protocol", "sources", "tcp"]
