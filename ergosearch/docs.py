"""Keep the key table of docs/case-format.md in step with the set-up schema.

    python -m ergosearch.docs docs/case-format.md
"""

from __future__ import annotations

import sys
from pathlib import Path

from ergosearch.case.settings import keys_table

BEGIN = "<!-- keys:begin (generated from ergosearch/case/settings.py by `make docs`) -->"
END = "<!-- keys:end -->"


def render(text: str) -> str:
    """The document with the table between the markers replaced by the schema's table."""
    if BEGIN not in text or END not in text:
        raise ValueError("the document has no keys:begin / keys:end markers")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{keys_table()}\n{END}{tail}"


def main(argv: list[str]) -> int:
    path = Path(argv[0] if argv else "docs/case-format.md")
    path.write_text(render(path.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
