"""MkDocs hook: the manual's links to repository files outside docs/ work on GitHub and on the site.

The pages link to committed results, scripts and examples by relative paths (``../results/...``),
which GitHub renders. MkDocs knows only docs/, so for the site: a linked or shown picture outside
docs/ is copied in at its repository path and the link is pointed at the copy; a link to any other
file outside docs/ keeps its text and shows the path; a link to a path that does not exist in the
repository is a warning, which ``mkdocs build --strict`` turns into a failure.
"""

from __future__ import annotations

import logging
import posixpath
import re
from pathlib import Path

from mkdocs.structure.files import File, Files

ROOT = Path(__file__).resolve().parents[1]
LINK = re.compile(r"(!?)\[([^\]\n]*)\]\(([^)\s]+)\)")
PICTURES = (".png", ".svg", ".jpg", ".gif")
log = logging.getLogger("mkdocs.hooks.docs_hooks")


def _outside(page_uri: str, url: str) -> str | None:
    """The repository path a relative link of docs/``page_uri`` leaves docs/ for, else None."""
    if re.match(r"^[a-z][a-z0-9+.-]*:|^#|^/", url):
        return None
    path = url.split("#", 1)[0]
    target = posixpath.normpath(posixpath.join("docs", posixpath.dirname(page_uri), path))
    return None if target.startswith("docs/") or target == "docs" else target


def on_files(files: Files, config) -> Files:
    """Copy every committed picture under results/ into the site at its repository path."""
    for picture in sorted((ROOT / "results").rglob("*")):
        if picture.suffix in PICTURES:
            uri = picture.relative_to(ROOT).as_posix()
            files.append(File(uri, str(ROOT), config["site_dir"], config["use_directory_urls"]))
    return files


def on_page_markdown(markdown: str, page, config, files: Files) -> str:
    page_uri = page.file.src_uri

    def rewrite(match: re.Match[str]) -> str:
        bang, text, url = match.groups()
        target = _outside(page_uri, url)
        if target is None:
            return match.group(0)
        if not (ROOT / target).exists():
            log.warning("%s links to %s, which is not in the repository", page_uri, target)
            return match.group(0)
        if target.endswith(PICTURES):
            here = posixpath.dirname(page_uri) or "."
            return f"{bang}[{text}]({posixpath.relpath(target, here)})"
        return text if "`" in text or target in text else f"{text} (`{target}`)"

    return LINK.sub(rewrite, markdown)
