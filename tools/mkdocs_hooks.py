"""mkdocs hooks for bco's documentation site (mkdocs.yml names this file; tools/docs.sh builds).

- ``reference/cli.md`` is generated at build time from clap's own description of the ``bco``
  command (``bco markdown-help``, clap-markdown's output), so the CLI reference lists every verb
  and flag as the binary parses them and is never written by hand. The binary is ``$BCO_BIN``,
  else the clone's release or debug build, else ``bco`` on ``PATH``.
- A tutorial page may hold runnable code only as included from the scripts CI runs
  (``--8<-- "docs/tutorials/NAME.py:section"``): a fenced ``python``, ``sh``, ``bash`` or
  ``console`` block written into the page fails the build, so the pages cannot drift from the
  code that is tested.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
RUNNABLE = {"python", "py", "sh", "bash", "console", "shell"}
FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<lang>[\w+-]*)[^\n]*$")
INCLUDE = re.compile(r"^\s*-{1,}8<-{1,}\s")


def _bco_binary() -> str:
    named = os.environ.get("BCO_BIN")
    if named:
        return named
    for profile in ("release", "debug"):
        built = ROOT / "target" / profile / "bco"
        if built.is_file():
            return str(built)
    found = shutil.which("bco")
    if found:
        return found
    raise PluginError(
        "the CLI reference needs the bco binary: build it (cargo build -p bco-cli), set "
        "$BCO_BIN, or run tools/docs.sh, which does both"
    )


def _cli_reference() -> str:
    binary = _bco_binary()
    try:
        done = subprocess.run(
            [binary, "markdown-help"], check=True, capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.SubprocessError) as e:
        raise PluginError(f"{binary} markdown-help failed: {e}") from e
    return done.stdout


def on_files(files, config):
    files.append(
        File.generated(config, "reference/cli.md", content=_cli_reference())
    )
    return files


def _fenced_blocks(markdown: str):
    """(language, first line number, body lines) of each fenced block."""
    lines = markdown.splitlines()
    i = 0
    while i < len(lines):
        opening = FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        fence, start, body = opening["fence"], i + 1, []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i])
            i += 1
        yield opening["lang"].lower(), start, body
        i += 1


def on_page_markdown(markdown, page, config, files):
    if not page.file.src_uri.startswith("tutorials/"):
        return markdown
    for lang, line, body in _fenced_blocks(markdown):
        if lang not in RUNNABLE:
            continue
        written = [text for text in body if text.strip() and not INCLUDE.match(text)]
        if written:
            raise PluginError(
                f"{page.file.src_uri}:{line}: a {lang} block written into a tutorial page; "
                "put the code in the tutorial's script under docs/tutorials/ (which CI runs) "
                'and include it with --8<-- "docs/tutorials/SCRIPT:section"'
            )
    return markdown
