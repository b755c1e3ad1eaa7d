"""Shared fixtures: the CLI (``cargo xtask``, built on first use) and one gait of each."""

import json
import subprocess
from pathlib import Path

import pytest

import hybrid_ocp as ho

ROOT = Path(__file__).resolve().parents[3]


def xtask(*args: str) -> str:
    """Runs ``cargo xtask ARGS`` at the repository root and returns its stdout."""
    r = subprocess.run(["cargo", "xtask", *args], cwd=ROOT, capture_output=True, text=True)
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
