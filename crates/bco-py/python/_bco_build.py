"""The build backend of bco-rl (PEP 517): maturin's, plus MuJoCo 3.17.0's C library.

bco's MuJoCo envs link ``libmujoco.so.3.17.0``. A clone has it in ``third_party/mujoco``
(``tools/setup_mujoco.sh``; ``.cargo/config.toml`` points the build at it), and the released
wheel carries a copy that ``auditwheel repair`` grafts in (``tools/build_wheel.sh``). A build
from the source distribution has neither, so here the library comes from the ``mujoco==3.17.0``
wheel (an extra build requirement, PyPI's own copy of the same file): the build links it, and
the built wheel carries it in ``bco_rl.libs/``, where the extension's rpath looks
(``crates/bco-py/build.rs``). Where ``MUJOCO_DYNAMIC_LINK_DIR`` is set, or the clone's copy is
there, maturin runs as it is.
"""

from __future__ import annotations

import base64
import contextlib
import csv
import hashlib
import io
import os
import tempfile
import zipfile
from typing import Any, Iterator, Mapping, Optional

import maturin
from maturin import (  # noqa: F401 (the hooks this backend passes through)
    build_sdist,
    get_requires_for_build_sdist,
    prepare_metadata_for_build_editable,
    prepare_metadata_for_build_wheel,
)

MUJOCO = "mujoco==3.17.0"
LIBRARY = "libmujoco.so.3.17.0"


def _needs_mujoco() -> bool:
    """Whether the build must take libmujoco from the ``mujoco`` wheel (the current folder
    is the source tree: a clone's crates/bco-py, or the unpacked source distribution)."""
    if os.environ.get("MUJOCO_DYNAMIC_LINK_DIR"):
        return False
    clone = os.path.join("..", "..", "third_party", "mujoco", "lib", "libmujoco.so")
    return not os.path.exists(clone)


def get_requires_for_build_wheel(config_settings: Optional[Mapping[str, Any]] = None) -> list[str]:
    extra = [MUJOCO] if _needs_mujoco() else []
    return maturin.get_requires_for_build_wheel(config_settings) + extra


def get_requires_for_build_editable(
    config_settings: Optional[Mapping[str, Any]] = None,
) -> list[str]:
    extra = [MUJOCO] if _needs_mujoco() else []
    return maturin.get_requires_for_build_editable(config_settings) + extra


def build_wheel(
    wheel_directory: str,
    config_settings: Optional[Mapping[str, Any]] = None,
    metadata_directory: Optional[str] = None,
) -> str:
    return _build(maturin.build_wheel, wheel_directory, config_settings, metadata_directory)


def build_editable(
    wheel_directory: str,
    config_settings: Optional[Mapping[str, Any]] = None,
    metadata_directory: Optional[str] = None,
) -> str:
    return _build(maturin.build_editable, wheel_directory, config_settings, metadata_directory)


def _build(hook, wheel_directory, config_settings, metadata_directory) -> str:
    """Run maturin's ``hook`` with libmujoco found, then graft it into the wheel if needed."""
    with _mujoco_link_dir() as library:
        name = hook(wheel_directory, config_settings, metadata_directory)
    if library is not None:
        _graft(os.path.join(wheel_directory, name), library)
    return name


@contextlib.contextmanager
def _mujoco_link_dir() -> Iterator[Optional[str]]:
    """Point mujoco-rs's build script at the ``mujoco`` wheel's library for the duration of
    the build (it wants a folder with ``libmujoco.so``, which that wheel names only by its
    version); yields the library's path, or ``None`` where the build needs no help."""
    if not _needs_mujoco():
        yield None
        return
    import importlib.util

    spec = importlib.util.find_spec("mujoco")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError(
            f"building bco-rl needs MuJoCo's C library: install {MUJOCO} into the build "
            "environment, or set MUJOCO_DYNAMIC_LINK_DIR to a folder holding libmujoco.so 3.17.0"
        )
    library = os.path.join(spec.submodule_search_locations[0], LIBRARY)
    if not os.path.isfile(library):
        raise RuntimeError(f"the installed mujoco has no {LIBRARY}: install {MUJOCO}")
    with tempfile.TemporaryDirectory(prefix="bco-mujoco-") as folder:
        os.symlink(library, os.path.join(folder, "libmujoco.so"))
        os.symlink(library, os.path.join(folder, LIBRARY))
        os.environ["MUJOCO_DYNAMIC_LINK_DIR"] = folder
        try:
            yield library
        finally:
            del os.environ["MUJOCO_DYNAMIC_LINK_DIR"]


def _graft(wheel: str, library: str) -> None:
    """Add ``library`` to ``wheel`` as ``bco_rl.libs/libmujoco.so.3.17.0``, with its line in
    the wheel's RECORD (path, sha256, size), as auditwheel would (whose repair also needs
    patchelf, which a source build need not have)."""
    with open(library, "rb") as f:
        data = f.read()
    entry = f"bco_rl.libs/{LIBRARY}"
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    with zipfile.ZipFile(wheel) as z:
        items = [(info, z.read(info)) for info in z.infolist()]
    with zipfile.ZipFile(wheel, "w", zipfile.ZIP_DEFLATED) as z:
        for info, content in items:
            if info.filename.endswith(".dist-info/RECORD"):
                rows = list(csv.reader(io.StringIO(content.decode())))
                rows = [r for r in rows if r and r[0] != entry]
                rows.insert(len(rows) - 1, [entry, f"sha256={digest}", str(len(data))])
                out = io.StringIO()
                csv.writer(out, lineterminator="\n").writerows(rows)
                content = out.getvalue().encode()
            elif info.filename == entry:  # built again into the same file
                continue
            z.writestr(info, content)
        so = zipfile.ZipInfo(entry, date_time=(1980, 1, 1, 0, 0, 0))
        so.external_attr = 0o755 << 16
        so.compress_type = zipfile.ZIP_DEFLATED
        z.writestr(so, data)
