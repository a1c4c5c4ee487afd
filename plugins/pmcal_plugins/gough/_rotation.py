"""The platform's rotation matrix: :func:`pmcal.geometry.rotation_rpy` (kept for imports of this module)."""

from __future__ import annotations

from pmcal.geometry import rotation_rpy as rotation

__all__ = ["rotation"]
