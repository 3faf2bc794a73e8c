"""The machine's objectgrabber cache folder: derived URDFs, converted meshes, viewer arrays."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def cache_root() -> Path:
    """``$GRABBER_CACHE_DIR``, default ``<tmp>/objectgrabber-<uid>`` (created on first use)."""
    root = os.environ.get("GRABBER_CACHE_DIR")
    base = Path(root) if root else Path(tempfile.gettempdir()) / f"objectgrabber-{os.getuid()}"
    base.mkdir(parents=True, exist_ok=True)
    return base


def cache_folder(name: str) -> Path:
    """The cache's sub-folder ``name`` (created on first use)."""
    folder = cache_root() / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder
