#!/usr/bin/env python3
"""Generate config/shoot.yaml, the parameter tables of docs/parameters.md and README.md, and
config/foxglove_layout.json.

    ./dev py scripts/gen_docs.py          # rewrite what is out of date
    ./dev py scripts/gen_docs.py --check  # exit 1 (and say which) if a file is out of date

The sources are morphorod_core/parameters.py (PARAMETERS) and morphorod_ros/node_parameters.py
(NODE_PARAMETERS), and morphorod_ros/foxglove_conversions.py (layout). The parameter table lies between the markers <!-- params:begin --> and
<!-- params:end -->; the text around them is kept. docs/parameters.md is created from a template
if missing; README.md is only touched if it has the markers.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from morphorod_ros.param_docs import BEGIN, END, render_markdown_table, render_parameters_md, \
    render_yaml, splice  # noqa: E402

YAML_PATH = ROOT / "config" / "shoot.yaml"
MD_PATH = ROOT / "docs" / "parameters.md"
README_PATH = ROOT / "README.md"
LAYOUT_PATH = ROOT / "config" / "foxglove_layout.json"


def render_layout() -> str:
    """The Foxglove layout, indented for reading and diffs."""
    import json

    from morphorod_ros.foxglove_conversions import layout
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


def targets() -> dict[Path, str]:
    current_md = MD_PATH.read_text(encoding="utf-8") if MD_PATH.exists() else None
    out = {YAML_PATH: render_yaml(), MD_PATH: render_parameters_md(current_md),
           LAYOUT_PATH: render_layout()}
    if README_PATH.exists():
        readme = README_PATH.read_text(encoding="utf-8")
        if BEGIN in readme and END in readme:
            out[README_PATH] = splice(readme, render_markdown_table())
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if a generated file is out of date")
    args = parser.parse_args(argv)
    stale = []
    for path, text in targets().items():
        old = path.read_text(encoding="utf-8") if path.exists() else None
        if old == text:
            continue
        stale.append(path)
        if not args.check:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path.relative_to(ROOT)}")
    if args.check and stale:
        names = ", ".join(str(p.relative_to(ROOT)) for p in stale)
        print(f"out of date: {names} (run scripts/gen_docs.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
