"""Shared fixtures for the Python reference checks: build the Rust helpers they drive."""

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def target_dir():
    return pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))


def example_bin(package, name):
    """Build the example `name` of the workspace crate `package` (debug) and return its path."""
    subprocess.run(["cargo", "build", "--quiet", "-p", package, "--example", name], cwd=ROOT, check=True)
    path = target_dir() / "debug" / "examples" / name
    assert path.exists(), path
    return path


@pytest.fixture(scope="session")
def interop_bin():
    """The `mavlink_interop` example of sagscope-protocol (built once per session)."""
    return example_bin("sagscope-protocol", "mavlink_interop")


@pytest.fixture(scope="session")
def symmetry_refine_bin():
    """The `symmetry_refine` example of sagscope-firmware (built once per session)."""
    return example_bin("sagscope-firmware", "symmetry_refine")
