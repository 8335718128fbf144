"""Assemble README.md from docs/readme/README.template.md and the section files of docs/readme/.

The sections are written next to the code they describe (one file per part of the project); this
keeps the README one page for users. Run ``python docs/build_readme.py`` after editing a section.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent / "readme"
ROOT = HERE.parents[1]
#: section files in reading order
SECTIONS = ["core.md", "env.md", "planner.md", "experts.md", "agents.md", "figures.md", "performance.md", "design.md"]


def anchor(title: str) -> str:
    """GitHub's heading anchor."""
    a = re.sub(r"[^\w\- ]", "", title.strip().lower())
    return a.replace(" ", "-")


def build() -> str:
    template = (HERE / "README.template.md").read_text()
    parts, toc = [], []
    for name in SECTIONS:
        path = HERE / name
        if not path.is_file():
            continue
        text = path.read_text().strip() + "\n"
        parts.append(text)
        for line in text.splitlines():
            if line.startswith("## "):
                title = line[3:].strip()
                toc.append(f"- [{title}](#{anchor(title)})")
    return template.replace("{TOC}", "\n".join(toc)).replace("{SECTIONS}", "\n".join(parts))


def main() -> None:
    out = ROOT / "README.md"
    tmp = out.with_suffix(".md.tmp")
    tmp.write_text(build())
    os.replace(tmp, out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
