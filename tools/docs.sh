#!/usr/bin/env bash
# bco's documentation site, built into site/ with mkdocs (Material theme) in strict mode: a
# broken link, a missing include, an unresolved API cross-reference or code written into a
# tutorial page fails the build.
#
#     tools/docs.sh            # site/index.html
#     tools/docs.sh serve      # the same, served on http://127.0.0.1:8000 while you edit
#
# The pages are docs/; the Python API reference is generated from crates/bco-py/python's
# docstrings and stubs (mkdocstrings), the CLI reference from `bco markdown-help` (clap's own
# description of every verb and flag) by tools/mkdocs_hooks.py. The tutorials' code is the
# scripts under docs/tutorials/, which crates/bco-py/tests/test_tutorials.py runs.
# $BCO_BIN names the `bco` to describe; otherwise this builds the clone's (debug).
set -euo pipefail
cd "$(dirname "$0")/.."

say() { echo "docs: $*" >&2; }

if ! python3 -c "import mkdocs, material, mkdocstrings, mkdocstrings_handlers.python, pymdownx" \
    >/dev/null 2>&1; then
  say "installing tools/requirements-docs.txt"
  python3 -m pip install --quiet --disable-pip-version-check -r tools/requirements-docs.txt
fi
if [ -z "${BCO_BIN:-}" ]; then
  say "building bco (for the CLI reference)"
  cargo build --locked -p bco-cli
  BCO_BIN="${CARGO_TARGET_DIR:-$PWD/target}/debug/bco"
fi
export BCO_BIN
# Material's notice about its successor is not a warning of this site's.
export NO_MKDOCS_2_WARNING=1
if [ "${1:-}" = "serve" ]; then
  exec python3 -m mkdocs serve --strict
fi
python3 -m mkdocs build --strict --site-dir site
say "site/index.html"
