"""Shared fixtures: the default scene and small modified copies of it."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipeline.config import load_scene, read_yaml

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENE = ROOT / "config" / "config.yaml"


@pytest.fixture(scope="session")
def scene():
    """The default scene, validated."""
    return load_scene(DEFAULT_SCENE)


@pytest.fixture()
def scene_dict():
    """The default scene as a fresh plain dict (safe to modify)."""
    return read_yaml(DEFAULT_SCENE)
