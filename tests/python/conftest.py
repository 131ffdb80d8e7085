"""Shared fixtures for the Python reference checks: build the Rust helpers they drive."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def target_dir():
    return pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))


@pytest.fixture(scope="session")
def interop_bin():
    """The `mavlink_interop` example of sagscope-protocol (built once per session)."""
    subprocess.run(
        ["cargo", "build", "--quiet", "-p", "sagscope-protocol", "--example", "mavlink_interop"],
        cwd=ROOT,
        check=True,
    )
    path = target_dir() / "debug" / "examples" / "mavlink_interop"
    assert path.exists(), path
    return path
