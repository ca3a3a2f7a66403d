"""The README's [tune] key table is the one the code generates.

Run ``python3 tests/tune/test_tune_readme.py`` to rewrite it after changing a [tune] dataclass.
"""

from __future__ import annotations

import sys
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"
START = "<!-- tune-keys:start (generated from orchard_hil.tune.config; a test checks it) -->"
END = "<!-- tune-keys:end -->"


def generated_table() -> str:
    from orchard_hil.tune.config import key_rows
    from protocols.configfile import markdown_table

    return markdown_table(key_rows())


def test_tune_key_table_is_current():
    text = README.read_text()
    assert text.split(START, 1)[1].split(END, 1)[0].strip() == generated_table(), (
        "run: python3 tests/tune/test_tune_readme.py"
    )


if __name__ == "__main__":
    sys.path.insert(0, str(README.parent))
    text = README.read_text()
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    README.write_text(f"{head}{START}\n{generated_table()}\n{END}{tail}")
