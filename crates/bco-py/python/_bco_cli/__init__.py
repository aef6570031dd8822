"""The ``bco`` command of the Python package bco-rl: bco's Rust command line, run in this
process by the package's one native library, ``bco._bco``.

A module of its own, beside the package ``bco``, so that the command starts without
``bco/__init__.py``: that one imports Gymnasium to register bco's envs (some 0.3 s), which a
command needs only for a ``py:`` env, and then imports it itself.
"""

import importlib.machinery
import importlib.util
import os
import signal
import sys

# Imported here, on the main thread, before the command runs on its worker threads: the thread
# that first imports `threading` is the one Python waits for at exit, and a worker that steps
# a `py:` env (importing Gymnasium, which imports threading) lives as long as the process.
import threading  # noqa: F401


#: What to do when a MuJoCo model XML is missing from the installed gymnasium.
MODELS_REMEDY = (
    "the installed gymnasium has no such file: reinstall it "
    "(pip install --force-reinstall 'gymnasium>=1.4,<1.5')"
)


def unsupported(error: ImportError) -> str:
    """The message for a native library that does not load: what the wheel needs."""
    import platform

    return (
        f"bco's native library does not load here ({error}). The bco-rl wheel is for x86_64 "
        "Linux with glibc 2.27 or later and CPython 3.10 or later; this is "
        f"{platform.system()} {platform.machine()}, Python {platform.python_version()}. "
        "Elsewhere, build it from source with Rust installed: "
        "pip install --no-binary bco-rl bco-rl"
    )


def main() -> int:
    """Run ``bco`` on ``sys.argv`` and return its exit status (the console script's entry)."""
    # Ctrl-C ends the command at once, as it ends the binary: a run directory is safe against
    # a kill at any instant, and Python's own handler would only set a flag Rust never reads.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    # `--env py:MODULE:ID` imports MODULE from the current folder first, as `python -m` does.
    sys.path.insert(0, os.getcwd())
    native = _native()
    gymnasium = importlib.util.find_spec("gymnasium")
    if gymnasium is not None and gymnasium.submodule_search_locations:
        # Gymnasium 1.4's MuJoCo model XMLs, found without importing it (as bco/__init__.py).
        native.set_models_dir(
            os.path.join(gymnasium.submodule_search_locations[0], "envs", "mujoco", "assets"),
            MODELS_REMEDY,
        )
    return native.cli(["bco", *sys.argv[1:]], _command())


def _native():
    """``bco._bco``, loaded without running ``bco/__init__.py``; a later ``import bco`` (a
    ``py:`` env's module may do one) finds it in ``sys.modules`` and uses it."""
    if "bco._bco" in sys.modules:
        return sys.modules["bco._bco"]
    package = importlib.util.find_spec("bco")
    if package is None or not package.submodule_search_locations:
        raise SystemExit("bco: the package `bco` is not installed beside this command")
    folder = package.submodule_search_locations[0]
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = os.path.join(folder, "_bco" + suffix)
        if os.path.isfile(path):
            break
    else:
        raise SystemExit(f"bco: the native library bco/_bco*.so is missing from {folder}")
    spec = importlib.util.spec_from_file_location("bco._bco", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except ImportError as e:
        raise SystemExit(f"bco: {unsupported(e)}") from e
    sys.modules["bco._bco"] = module
    return module


def _command() -> str:
    """What a Slurm job script calls to run this bco again: the console script by its
    absolute path (under ``python -m bco``, the one installed beside this interpreter)."""
    here = os.path.abspath(sys.argv[0])
    if os.path.basename(here) == "__main__.py":
        beside = os.path.join(os.path.dirname(sys.executable), "bco")
        if os.path.isfile(beside):
            return beside
    return here
