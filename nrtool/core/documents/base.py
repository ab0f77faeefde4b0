"""The base of nrtool's result documents and the one-line message of a bad file.

A document is a frozen pydantic model of one JSON file that nrtool writes (``metrics.json``,
``manifest.json``). Policy for files written by older versions, so that old run directories
keep reading:

* every field a newer version added has a default (a missing key reads as that default);
* keys a model does not declare are kept (``extra="allow"``) and written back unchanged;
* a key of the wrong type is an error: :func:`validation_message` names the file and the
  field (``{path}: 'compute_times.snn.mean_s': Input should be a valid number``), and a
  section that must be an object says so (``{path}: 'params' must be a JSON object, got str``).

Writers build a document with the fields they produce and write :meth:`Document.to_json`:
only the fields that were given, so the file holds what the writer meant and nothing more.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    StrictBool,
    StrictFloat,
    StrictInt,
    ValidationError,
)

from nrtool.core.documents.jsonio import plain, read_json, write_json
from nrtool.errors import ReaderError

__all__ = [
    "Document",
    "JsonScalar",
    "load_object",
    "read_model",
    "validate_document",
    "validation_message",
]

M = TypeVar("M", bound=BaseModel)


#: a JSON scalar as written in a ``metrics`` table (numpy scalars are taken as their value)
JsonScalar = Annotated[StrictBool | StrictInt | StrictFloat | str | None, BeforeValidator(plain)]


class Document(BaseModel):
    """A frozen model of one JSON result file (module docstring for the extra-key policy)."""

    model_config = ConfigDict(frozen=True, extra="allow")

    def to_json(self) -> dict[str, Any]:
        """The fields that were set (extras included), as plain Python data for JSON."""
        return self.model_dump(mode="python", exclude_unset=True)

    def write(self, path: str | Path, *, finite: bool = False) -> Path:
        """Write :meth:`to_json` to ``path`` (temporary name + rename; sorted keys).

        Args:
            path: the output file.
            finite: NaN and ±inf as ``null`` (strict JSON).

        Raises:
            WriterError: the file cannot be written; names ``path``.
        """
        return write_json(path, self.to_json(), finite=finite)


_OBJECT_ERRORS = frozenset({"dict_type", "model_type", "model_attributes_type"})


def _field_path(
    data: object, loc: Sequence[int | str], missing: bool = False
) -> tuple[str, object]:
    """The dotted field of an error location and the value found there.

    Parts that do not index into ``data`` are pydantic's names of union members
    (``StageTime``, ``float``) and are left out, except the last one of a ``missing`` key.
    """
    parts: list[str] = []
    node: object = data
    for i, p in enumerate(loc):
        in_map = isinstance(node, Mapping) and p in node
        in_list = isinstance(node, list) and isinstance(p, int) and 0 <= p < len(node)
        if in_map or in_list:
            node = node[p]  # type: ignore[index]
        elif missing and i == len(loc) - 1 and isinstance(node, Mapping):
            node = None  # the missing key itself
        else:
            continue  # a union member's name
        parts.append(str(p))
    return ".".join(parts) or "(root)", node


def validation_message(path: Path, data: object, err: ValidationError, what: str) -> str:
    """One line naming ``path`` and the first bad field of ``err`` (wrong values before missing).

    Args:
        path: the file that was read.
        data: the parsed JSON that failed validation.
        err: the validation error.
        what: what the file should be (``"run metrics file"``), for errors without a field.
    """
    errors = sorted(err.errors(), key=lambda e: e["type"] == "missing")
    first = errors[0]
    field, value = _field_path(data, first["loc"], first["type"] == "missing")
    if first["type"] in _OBJECT_ERRORS:
        return f"{path}: {field!r} must be a JSON object, got {type(value).__name__}"
    if field == "(root)":
        return f"{path}: not a valid {what}: {first['msg']}"
    # a union (a metric: boolean, integer, number, string or null) fails once per member
    same = [e["msg"] for e in errors if _field_path(data, e["loc"], False)[0] == field]
    kinds = [m.removeprefix("Input should be a valid ") for m in same if "valid" in m]
    if len(kinds) > 1:
        got = f"{type(value).__name__} {json.dumps(value, default=str)[:40]}"
        return f"{path}: {field!r}: {got} is not a valid {', '.join(kinds)}"
    return f"{path}: {field!r}: {first['msg']}"


def load_object(path: str | Path, default_name: str) -> tuple[Path, dict[str, Any]]:
    """Parse the JSON object of a result file (``path``, or ``path/default_name`` for a folder).

    Returns:
        The file read and its parsed content.

    Raises:
        ReaderError: missing, not JSON, or not an object (one line naming the file).
    """
    p = Path(path)
    if p.is_dir():
        p = p / default_name
    data = read_json(p)
    if not isinstance(data, dict):
        msg = f"{p}: expected a JSON object, got {type(data).__name__}"
        raise ReaderError(msg)
    return p, data


def validate_document(path: Path, data: dict[str, Any], model: type[M], what: str) -> M:
    """``model`` validated from the content of ``path``.

    Raises:
        ReaderError: a field of the wrong type or missing (:func:`validation_message`).
    """
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ReaderError(validation_message(path, data, err, what)) from None


def read_model(path: str | Path, model: type[M], *, default_name: str, what: str) -> M:
    """Read and validate one result file as ``model`` (:func:`load_object`, then validation).

    Args:
        path: the file, or the folder that holds ``default_name``.
        model: the document model.
        default_name: the file name inside a folder (``summary.json`` …).
        what: what the file is, for messages (``"compare-methods summary"``).

    Raises:
        ReaderError: one line naming the file (and the field, for a bad value).
    """
    p, data = load_object(path, default_name)
    return validate_document(p, data, model, what)
