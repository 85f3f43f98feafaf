"""Shared test fixtures: the data folder ``../shared/data`` beside the project root."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("NURBSFIT_DATA", ROOT.parent / "shared" / "data"))


def data_path(rel: str) -> Path:
    """Path of a file in ``../shared/data``; skip the test with a reason when missing."""
    p = DATA / rel
    if not p.exists():
        pytest.skip(f"test data {p} not found (expected ../shared/data beside the project root)")
    return p


@pytest.fixture
def data_dir() -> Path:
    if not DATA.is_dir():
        pytest.skip(f"test data folder {DATA} not found (expected ../shared/data beside the project root)")
    return DATA


def have_matplotlib() -> bool:
    """Whether the extra ``viz`` (matplotlib) is installed; without it the PNGs are skipped."""
    import importlib.util

    try:
        return importlib.util.find_spec("matplotlib") is not None
    except (ImportError, ValueError):
        return False


def pictures(*names: str) -> tuple:
    """``names`` (PNG outputs) where matplotlib is installed, else none: the bare install skips them."""
    return names if have_matplotlib() else ()
