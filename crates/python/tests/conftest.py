"""Shared fixtures: the CLI (``cargo xtask``, built on first use) and one gait of each."""

import json
import os
import subprocess
from pathlib import Path

import pytest

import hybrid_ocp as ho

ROOT = Path(__file__).resolve().parents[3]


def xtask(*args: str) -> str:
    """Runs ``cargo xtask ARGS`` (or the binary ``$HYBRID_OCP_XTASK``) at the repository root; returns its stdout."""
    binary = os.environ.get("HYBRID_OCP_XTASK")
    command = [binary] if binary else ["cargo", "xtask"]
    r = subprocess.run([*command, *args], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, f"cargo xtask {' '.join(args)} exited {r.returncode}: {r.stderr}"
    return r.stdout


@pytest.fixture(scope="session")
def cli_gait_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cli")
    xtask("optimize", "--out", str(out))
    return out


@pytest.fixture(scope="session")
def py_gait() -> ho.Gait:
    return ho.optimize_gait()


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


TIMINGS = {"seconds", "profile", "created_unix"}


def without_timings(v, also=()):
    """An artifact's JSON value without its wall times and creation time (and the keys ``also``)."""
    if isinstance(v, dict):
        return {k: without_timings(x, also) for k, x in v.items() if k not in TIMINGS and k not in also}
    if isinstance(v, list):
        return [without_timings(x, also) for x in v]
    return v
