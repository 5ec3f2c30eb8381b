"""Shared fixtures. Kept small and generic: test modules build their own scenes."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

REPO_ROOT = Path(__file__).resolve().parents[1]


# The test machines are small shared CPUs: torch's intra-op threads spin against each other
# and other jobs there (measured 16x slower elementwise ops with 2 threads under load).
torch.set_num_threads(int(os.environ.get("FIELDSDK_TEST_THREADS", "1")))


def shared_data_path() -> Path:
    """Where the real data lives: ``$FIELDSDK_SHARED_DATA``, default ``<repo>/../shared/data``."""
    return Path(os.environ.get("FIELDSDK_SHARED_DATA", REPO_ROOT.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path of the real data directory; skips the test (with the reason) when it is absent."""
    path = shared_data_path()
    if not path.is_dir():
        pytest.skip(f"real data not found at {path} (set FIELDSDK_SHARED_DATA to its directory)")
    return path


@pytest.fixture(scope="session")
def fifa_camera_files(shared_data: Path) -> list[Path]:
    """The real FIFA Skeletal Tracking Light 2026 camera files; skips when there are none."""
    files = sorted((shared_data / "fifa-light-2026" / "cameras").glob("*.npz"))
    if not files:
        pytest.skip(f"no camera files under {shared_data / 'fifa-light-2026' / 'cameras'}")
    return files
