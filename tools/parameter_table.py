"""Write the localizer's parameter table into docs/node.md from the parameters' own declarations.

`python tools/parameter_table.py` rewrites the block between the markers; test/test_docs.py checks
that the block, config/localizer.yaml and eposenet_ros/localizer_parameters.py agree.
"""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
NODE_DOC = ROOT / "docs" / "node.md"
BEGIN, END = "<!-- parameters:begin -->", "<!-- parameters:end -->"


def parameter_table() -> str:
    """The markdown table of every node parameter: name, default and description, in declaration order."""
    from eposenet_ros.localizer_parameters import DEFAULTS, DESCRIPTIONS

    rows = ["| parameter | default | description |", "|---|---|---|"]
    rows += [f"| `{name}` | `{json.dumps(default)}` | {DESCRIPTIONS[name].description} |"
             for name, default in DEFAULTS.items()]
    return "\n".join(rows)


def documented_table(text: str) -> str:
    """The table between the markers of ``text`` (docs/node.md)."""
    match = re.search(re.escape(BEGIN) + r"\n(.*?)\n" + re.escape(END), text, re.S)
    if match is None:
        raise ValueError(f"{NODE_DOC} has no {BEGIN} ... {END} block")
    return match.group(1)


def main() -> int:
    text = NODE_DOC.read_text()
    new = text.replace(documented_table(text), parameter_table())
    NODE_DOC.write_text(new)
    print(f"{NODE_DOC}: parameter table {'unchanged' if new == text else 'rewritten'}")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
