"""Shared fixtures: a seeded generator, the real test meshes, and one headless GL context."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
#: The shared test meshes live beside the project, never inside it (see ../shared/meshes/README.md).
MESHES = Path(os.environ.get("JNDLAB_MESHES", REPO.parent / "shared" / "meshes"))


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator with a fixed seed: every test is deterministic."""
    return np.random.default_rng(20161101)


@pytest.fixture(scope="session")
def meshes_dir() -> Path:
    if not MESHES.is_dir():
        pytest.skip(f"test meshes folder {MESHES} is absent (set JNDLAB_MESHES to its location)")
    return MESHES


@pytest.fixture(scope="session")
def mesh_path(meshes_dir):
    """``mesh_path("buste.off")`` -> the shared mesh file; a missing file is a failure, not a skip."""

    def get(name: str) -> Path:
        path = meshes_dir / name
        assert path.is_file(), f"test mesh {path} is missing from {meshes_dir}"
        return path

    return get
