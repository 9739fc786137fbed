"""MkDocs hooks: fill the generated sections of the pages at build time (see ``docs/gen``).

A line ``<!-- gen: NAME -->`` in a page is replaced by ``gen.generate(NAME)``. Each section is
generated once per build. A generator that fails, or an unknown name, fails the build.

The figures live under ``results/`` beside the results that made them, and are added to the site
under ``figures/`` (``gen.figures``): the files of ``results/figures/`` as ``figures/<name>``, and every
PNG of another result folder with its folder, ``results/<folder>/<name>.png`` as
``figures/<folder>/<name>.png``. A page links them relative to the docs root (``../figures/NAME.png``
from a page one folder down). A generated section that shows a result's figure links it only when its
file exists (``gen.study``), so the strict build passes before a run has written it.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import time
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS))
sys.path.insert(0, str(DOCS.parent))
os.environ.setdefault("PREFCVAE_JIT", "0")  # nothing here plans; never start a compiler

from gen import generate  # noqa: E402
from gen.figures import figure_uris  # noqa: E402
from mkdocs.structure.files import File, Files  # noqa: E402

MARKER = re.compile(r"^<!-- gen: ([\w-]+) -->$", re.M)
log = logging.getLogger("mkdocs.hooks.gen")
_cache: dict[str, str] = {}


def on_pre_build(config, **kwargs) -> None:
    _cache.clear()


def on_files(files: Files, config, **kwargs) -> Files:
    for uri, path in figure_uris().items():
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, abs_src_path=str(path)))
    return files


def _section(name: str) -> str:
    if name not in _cache:
        start = time.perf_counter()
        _cache[name] = generate(name)
        log.debug("generated %s in %.1f s", name, time.perf_counter() - start)
    return _cache[name]


def on_page_markdown(markdown: str, page, config, files, **kwargs) -> str:
    return MARKER.sub(lambda m: _section(m.group(1)), markdown)
