"""Shared fixtures of the Python package's tests (run by tools/test.sh after the Rust ones)."""

import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(autouse=True, scope="session")
def _cache_dir(tmp_path_factory):
    """One cache of normalization constants and in-memory datasets for the session, away
    from the user's; Stable-Baselines3's logger folder with it (unset, every `learn` leaves an
    empty `SB3-<date>` folder in the system's temporary directory)."""
    os.environ["BCO_CACHE_DIR"] = str(tmp_path_factory.mktemp("bco-cache"))
    os.environ["SB3_LOGDIR"] = str(tmp_path_factory.mktemp("sb3-logs"))
    yield


def bco_cli() -> str:
    """The `bco` command: $BCO_BIN, else the workspace's build, else PATH."""
    if os.environ.get("BCO_BIN"):
        return os.environ["BCO_BIN"]
    for profile in ("debug", "release"):
        exe = ROOT / "target" / profile / "bco"
        if exe.is_file():
            return str(exe)
    exe = shutil.which("bco")
    if exe is None:
        pytest.fail("no bco command: build it (cargo build -p bco-cli) or set BCO_BIN")
    return exe


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [bco_cli(), *args], check=True, capture_output=True, text=True, timeout=900
    )


@pytest.fixture(scope="session")
def mountaincar_demos(tmp_path_factory) -> Path:
    """30 demonstrations of the scripted MountainCar epsilon-expert, written by `bco demos
    collect` (the CLI), as tools/demo.sh records them."""
    out = tmp_path_factory.mktemp("demos") / "mountaincar"
    run_cli(
        "demos", "collect", "--env", "MountainCar-v0", "--expert", "scripted",
        "--epsilon", "0.01", "--episodes", "30", "--seed", "0", "--out", str(out),
    )
    return out
