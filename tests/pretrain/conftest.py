"""Shared setup of the pre-training tests: one torch thread (restored after each test), and
small image sets written in the test."""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterator

import pytest
import torch

from mvp.pretrain.data import make_synthetic_images


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    # The tiny models are dominated by per-op overhead; on a shared 2-core machine a second
    # thread mostly waits for the first.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def write_corrupt(folder: pathlib.Path) -> list[str]:
    """Two unreadable "images": random bytes, and a JPEG cut in half."""
    folder.mkdir(parents=True, exist_ok=True)
    garbage = folder / "garbage.jpg"
    garbage.write_bytes(os.urandom(300))
    good = make_synthetic_images(folder / "src", 1, 64, seed=99)[0]
    data = pathlib.Path(good).read_bytes()
    truncated = folder / "truncated.jpg"
    truncated.write_bytes(data[: len(data) // 2])
    pathlib.Path(good).unlink()
    return [str(garbage), str(truncated)]


@pytest.fixture(scope="session")
def images(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """A folder of 16 synthetic 64 x 64 JPEGs."""
    root = tmp_path_factory.mktemp("images")
    make_synthetic_images(root, 16, 64, seed=0)
    return root
