"""The sheets a user writes (``config/videos.tsv``, ``config/cameras.tsv``): read and checked
against their JSON schemas (``workflow/schemas/videos.schema.yaml``, ``cameras.schema.yaml``).

A sheet is a tab-separated table with a header row; lines starting with ``#`` are comments and
an empty cell is an absent value. Cells of ``integer`` and ``number`` columns are parsed as
such. Every problem is reported in one short line naming the sheet, the row (data rows count
from 1, as in a spreadsheet below its header) with its id, the column, what is wrong and what
to do (:class:`SheetError`); all problems of a sheet are reported at once, up to ten.
"""

from __future__ import annotations

import os
from pathlib import Path

import jsonschema
import pandas as pd

__all__ = ["SheetError", "read_sheet"]

_MAX_PROBLEMS = 10


class SheetError(ValueError):
    """A sheet a user wrote is invalid; the message names sheet, row, column and remedy."""


def _parse(value: str, kind: str | list | None) -> object:
    """``value`` as the schema's ``kind`` where it parses, else as it is (the schema says why)."""
    kinds = kind if isinstance(kind, list) else [kind]
    try:
        if "integer" in kinds and value.lstrip("+-").isdigit():
            return int(value)
        if "number" in kinds:
            return float(value)
    except ValueError:
        pass
    return value


def _problem(error: jsonschema.ValidationError, schema: dict) -> tuple[str, str]:
    """``(column, problem)`` of one schema error of a row."""
    if error.validator == "required":
        column = error.message.split("'")[1]
        return column, "is required but empty or missing"
    if error.validator == "dependentRequired":
        column = error.message.split("'")[1]
        return column, f"is required ({error.message})"
    column = str(error.absolute_path[0]) if error.absolute_path else "?"
    description = schema["properties"].get(column, {}).get("description", "")
    return column, f"{error.message}" + (f" ({description})" if description else "")


def _check_cell_counts(path: Path, id_column: str) -> None:
    """:class:`SheetError` naming the first data row of the sheet at ``path`` with more cells
    than its header (comments and lines of spaces skipped, rows counted, as pandas does)."""
    try:
        text = path.read_text()
    except UnicodeDecodeError as error:
        raise SheetError(
            f"sheet {path} is not UTF-8 text ({error.reason} at byte {error.start}); "
            "save it as a UTF-8 tab-separated file"
        ) from None
    lines = [line.split("#", 1)[0] for line in text.splitlines()]
    lines = [line.split("\t") for line in lines if line.strip(" ")]
    if not lines:
        return
    header = lines[0]
    for number, cells in enumerate(lines[1:], start=1):
        if len(cells) > len(header):
            name = cells[header.index(id_column)] if id_column in header else "?"
            raise SheetError(
                f"sheet {path}, row {number} ({id_column} {name}): {len(cells)} cells but the "
                f"header has {len(header)} columns; remove the extra cells (a stray tab?) or "
                "name their column in the header"
            )


def read_sheet(path: str | os.PathLike, schema: dict, config_key: str) -> pd.DataFrame:
    """The sheet at ``path`` (config key ``config_key``), checked against ``schema``; one row per
    line, indexed by the first required column (the id), absent cells filled with the schema's
    defaults or ``None``. Raises :class:`SheetError` (module docstring)."""
    path = Path(path)
    if not path.is_file():
        raise SheetError(f"sheet {path} (config key `{config_key}`) does not exist")
    id_column = schema["required"][0]
    _check_cell_counts(path, id_column)
    try:
        table = pd.read_csv(path, sep="\t", dtype=str, comment="#", keep_default_na=False)
    except pd.errors.ParserError as error:
        raise SheetError(f"sheet {path} cannot be read as a TSV table: {error}") from None
    properties = schema["properties"]
    unknown = [c for c in table.columns if c not in properties]
    missing = [c for c in schema["required"] if c not in table.columns]
    if unknown or missing:
        parts = [f"unknown column(s) {unknown}"] * bool(unknown)
        parts += [f"missing column(s) {missing}"] * bool(missing)
        raise SheetError(
            f"sheet {path}: {'; '.join(parts)}; the columns are {sorted(properties)} "
            f"(see {schema.get('title', 'its schema')})"
        )
    validator = jsonschema.Draft202012Validator(schema)
    rows, problems = [], []
    for number, cells in enumerate(table.to_dict("records"), start=1):
        row = {
            column: _parse(value.strip(), properties[column].get("type"))
            for column, value in cells.items()
            if value.strip()
        }
        name = row.get(id_column, "?")
        for error in sorted(validator.iter_errors(row), key=str):
            column, problem = _problem(error, schema)
            problems.append(
                f"{path}, row {number} ({id_column} {name}), column {column}: {problem}"
            )
        rows.append(
            {column: row.get(column, spec.get("default")) for column, spec in properties.items()}
        )
    if problems:
        shown = problems[:_MAX_PROBLEMS] + [f"... and {len(problems) - _MAX_PROBLEMS} more"] * (
            len(problems) > _MAX_PROBLEMS
        )
        raise SheetError(f"sheet {path} is invalid; fix these cells:\n  " + "\n  ".join(shown))
    sheet = pd.DataFrame(rows, columns=list(properties), dtype=object)
    repeated = sorted(set(sheet[id_column][sheet[id_column].duplicated()]))
    if repeated:
        raise SheetError(f"sheet {path}: {id_column} ids must be unique; repeated: {repeated}")
    return sheet.set_index(id_column, drop=False)
