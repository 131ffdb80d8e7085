"""Runs the companion's `geometry_reference` example (our camera / geodesy values) for the reference checks."""

import os
import shutil
import subprocess

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def run(mode, rows, *args):
    """Feed `rows` (N×k) to the example in `mode`; return an N×m float array (NaN rows where undefined)."""
    if shutil.which("cargo") is None:
        pytest.skip("cargo not available")
    text = "\n".join(" ".join(repr(float(x)) for x in r) for r in rows) + "\n"
    cmd = ["cargo", "run", "-q", "-p", "sagscope-companion", "--example", "geometry_reference", "--", mode]
    cmd += [str(a) for a in args]
    out = subprocess.run(cmd, input=text, capture_output=True, text=True, cwd=ROOT, check=True).stdout
    return np.array([[float(x) for x in line.split()] for line in out.strip().splitlines()], dtype=object)
