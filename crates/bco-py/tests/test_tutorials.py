"""The documentation site's tutorials, run as written: each page (docs/tutorials/*.md) includes
its code from the scripts under docs/tutorials/, and these tests run those scripts in order, in
a fresh folder, with the `bco` under test first on PATH. mkdocs refuses a tutorial page with
code of its own (tools/mkdocs_hooks.py), so what a reader copies is what ran here."""

import importlib.util
import os
import re
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, bco_cli

DOCS = ROOT / "docs"
TUTORIALS = DOCS / "tutorials"

# Each page with code (its path under docs/): the files it needs beside it, then its scripts
# (under docs/tutorials/) in the order a reader runs them.
PAGES = {
    "getting-started.md": ([], ["first_experiment.sh"]),
    "tutorials/own-env.md": (["line_world.py", "line_world.toml"], ["own_env.py", "own_env.sh"]),
    "tutorials/own-logs.md": ([], ["make_logs.py", "own_logs.py", "own_logs.sh"]),
    "tutorials/paper-figures.md": ([], ["paper_figures.sh"]),
    "tutorials/slurm.md": ([], ["slurm.sh"]),
    "tutorials/tensorboard.md": ([], ["tensorboard.sh", "tensorboard_read.py"]),
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_tutorial(page: str, folder: Path) -> str:
    needs, scripts = PAGES[page]
    for name in needs:
        shutil.copy(TUTORIALS / name, folder / name)
    # The clone's configs and sweeps, as a reader who runs from the clone's root has them.
    for tree in ("configs", "sweeps"):
        shutil.copytree(ROOT / tree, folder / tree)
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join(
        [str(Path(bco_cli()).parent), str(Path(sys.executable).parent), env.get("PATH", "")]
    )
    env["PORT"] = str(_free_port())
    out = []
    for name in scripts:
        command = [sys.executable if name.endswith(".py") else "bash", str(TUTORIALS / name)]
        done = subprocess.run(
            command, cwd=folder, env=env, capture_output=True, text=True, timeout=1200
        )
        out.append(done.stdout)
        assert done.returncode == 0, (
            f"{name} failed ({done.returncode}):\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}"
        )
    return "\n".join(out)


def test_every_tutorial_script_is_run_and_every_page_has_its_scripts():
    listed = {name for needs, scripts in PAGES.values() for name in needs + scripts}
    on_disk = {p.name for p in TUTORIALS.iterdir() if p.suffix in (".py", ".sh", ".toml")}
    assert on_disk == listed, f"scripts no test runs: {on_disk - listed}; missing: {listed - on_disk}"
    pages = {f"tutorials/{p.name}" for p in TUTORIALS.glob("*.md")}
    assert pages == {page for page in PAGES if page.startswith("tutorials/")}, pages
    for page, (needs, scripts) in PAGES.items():
        text = (DOCS / page).read_text()
        included = set(re.findall(r'--8<-- "docs/tutorials/([\w.]+?)(?::[\w-]+)?"', text))
        assert included == set(needs + scripts), (page, included)


def _docs_hooks():
    """tools/mkdocs_hooks.py, which needs mkdocs (tools/requirements-docs.txt, installed by
    tools/docs.sh)."""
    try:
        import mkdocs  # noqa: F401
    except ImportError as e:
        if os.environ.get("BCO_REQUIRE_INTEROP") == "1":
            pytest.fail(f"mkdocs is missing (BCO_REQUIRE_INTEROP=1): {e}; run tools/docs.sh")
        pytest.skip("no mkdocs (tools/docs.sh installs it)")
    spec = importlib.util.spec_from_file_location("mkdocs_hooks", ROOT / "tools" / "mkdocs_hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)
    return hooks


class _Page:
    def __init__(self, src_uri):
        self.file = type("File", (), {"src_uri": src_uri})()


def test_the_site_refuses_code_written_into_a_tutorial_page():
    hooks = _docs_hooks()
    included = 'Text.\n\n```python\n--8<-- "docs/tutorials/own_env.py:demos"\n```\n'
    written = included + "\n```sh\nbco train --algo bc\n```\n"
    assert hooks.on_page_markdown(included, _Page("tutorials/x.md"), None, None) == included
    with pytest.raises(hooks.PluginError, match=r"tutorials/x.md:7: a sh block written"):
        hooks.on_page_markdown(written, _Page("tutorials/x.md"), None, None)
    # Other pages may hold code of their own; a tutorial may show output or config as text.
    assert hooks.on_page_markdown(written, _Page("guide/cli.md"), None, None) == written
    shown = included + "\n```text\niter  env steps\n```\n"
    assert hooks.on_page_markdown(shown, _Page("tutorials/x.md"), None, None) == shown


def test_the_cli_reference_is_the_binarys_own(monkeypatch):
    hooks = _docs_hooks()
    monkeypatch.setenv("BCO_BIN", bco_cli())
    page = hooks._cli_reference()
    assert "## `bco sweep submit`" in page and "`--no-tensorboard`" in page, page[:500]


def test_first_experiment(tmp_path):
    out = _run_tutorial("getting-started.md", tmp_path)
    assert "bco-star K=1 (seed 0)" in out, out


def test_own_env(tmp_path):
    out = _run_tutorial("tutorials/own-env.md", tmp_path)
    assert "random policy:" in out
    assert (tmp_path / "runs" / "line-world-cli" / "summary.json").is_file()


def test_own_logs(tmp_path):
    out = _run_tutorial("tutorials/own-logs.md", tmp_path)
    assert "read by Minari" in out
    assert re.search(r"bco-star K=1", out), out


def test_paper_figures(tmp_path):
    out = _run_tutorial("tutorials/paper-figures.md", tmp_path)
    assert "bco-star" in out and "bc" in out


def test_slurm(tmp_path):
    if shutil.which("sbatch") is None and (
        os.environ.get("CI") == "true" or os.environ.get("BCO_REQUIRE_SLURM") == "1"
    ):
        pytest.fail("no sbatch, and this run requires Slurm: start tools/slurm-local.sh")
    out = _run_tutorial("tutorials/slurm.md", tmp_path)
    if shutil.which("sbatch") is not None:
        assert "8 done" in out, out


def test_tensorboard(tmp_path):
    if shutil.which("tensorboard", path=str(Path(sys.executable).parent)) is None:
        pytest.fail("no tensorboard command beside this Python: tools/requirements-python.txt")
    out = _run_tutorial("tutorials/tensorboard.md", tmp_path)
    assert "eval/normalized_reward" in out, out
