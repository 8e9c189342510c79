"""Plain-text tables: what ``ems`` prints without ``--json``, and the Markdown of ``ems bench``.

:func:`format_table` takes rows (dicts) and (field, header with unit, format)
columns; a missing or None value prints as ``-`` (in the table only: files and
JSON keep it missing); numeric columns are right-aligned.
:func:`format_markdown_table` writes the same columns as a Markdown pipe
table. A library module, so that the benchmark writer and every
command-line front end (``ems.cli``, ``ems.forward.cli``, ``ems.diagnosis.cli``)
format alike without importing each other.
"""

from __future__ import annotations

from typing import Sequence


def format_table(rows: Sequence[dict], columns) -> str:
    """Plain-text table of ``rows`` with the given (field, header, format) columns."""
    cells = [[header for _, header, _ in columns]]
    for row in rows:
        cells.append([fmt.format(row[key]) if row.get(key) is not None else "-"
                      for key, _, fmt in columns])
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    numeric = [all(_is_number(r[i]) for r in cells[1:]) for i in range(len(columns))]
    lines = []
    for j, row in enumerate(cells):
        lines.append("  ".join(c.rjust(w) if numeric[i] else c.ljust(w)
                               for i, (c, w) in enumerate(zip(row, widths))).rstrip())
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def decimals_for(values, max_decimals: int = 4) -> int:
    """Fewest decimals (up to ``max_decimals``) that write every one of ``values`` exactly.

    One count for a whole column, so ``0.35`` and ``0.5067`` are not printed
    as ``0.35`` beside ``0.506667``.
    """
    finite = [float(v) for v in values if v is not None and float(v) == float(v)]
    for d in range(max_decimals + 1):
        if all(abs(v - round(v, d)) <= 1e-9 * max(1.0, abs(v)) for v in finite):
            return d
    return max_decimals


def _cells(rows, columns, missing="-"):
    return [[fmt.format(row[key]) if row.get(key) is not None else missing
             for key, _, fmt in columns] for row in rows]


def format_markdown_table(rows: Sequence[dict], columns) -> str:
    """A Markdown (GitHub) pipe table of ``rows``; numeric columns right-aligned.

    A missing value is an empty cell; a ``|`` inside a cell is escaped, so a
    cell never splits into two.
    """
    body = _cells(rows, columns, missing="")
    numeric = [bool(body) and all(_is_number(r[i] or "-") for r in body)
               for i in range(len(columns))]

    def line(cells):
        return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"
    rule = "|" + "|".join("---:" if n else "---" for n in numeric) + "|"
    return "\n".join([line([h for _, h, _ in columns]), rule] + [line(r) for r in body])


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return text == "-"
    return True
