"""Typed result documents: the JSON files nrtool writes, as frozen pydantic models.

* :mod:`~nrtool.core.documents.runs` — ``metrics.json`` of every run kind and
  :func:`~nrtool.core.documents.runs.read_document`;
* :mod:`~nrtool.core.documents.manifest` — ``manifest.json`` (:class:`RunManifest`);
* :mod:`~nrtool.core.documents.jsonio` — the one JSON writer/reader (numpy values, NaN policy,
  atomic writes);
* :mod:`~nrtool.core.documents.base` — the base model, :func:`read_model` (read + validate one
  file) and the one-line error of a bad file.

Each document is built in one place (the writer of its run kind) and validated when read.
"""

from __future__ import annotations

from nrtool.core.documents.base import (
    Document,
    JsonScalar,
    load_object,
    read_model,
    validate_document,
    validation_message,
)
from nrtool.core.documents.jsonio import json_text, read_json, write_json
from nrtool.core.documents.manifest import (
    MANIFEST,
    MANIFEST_FORMAT,
    RunManifest,
    RunParams,
    read_manifest,
    write_manifest,
)
from nrtool.core.documents.runs import (
    METRICS,
    BaselineRef,
    CallStats,
    CompareRunDocument,
    EmulateRunDocument,
    MethodsRunDocument,
    ReplayDocument,
    RunDocument,
    ScenarioRef,
    SnnRunDocument,
    StageTime,
    TrialDocument,
    document_model,
    read_document,
)

__all__ = [
    "MANIFEST",
    "MANIFEST_FORMAT",
    "METRICS",
    "BaselineRef",
    "CallStats",
    "CompareRunDocument",
    "Document",
    "EmulateRunDocument",
    "JsonScalar",
    "MethodsRunDocument",
    "ReplayDocument",
    "RunDocument",
    "RunManifest",
    "RunParams",
    "ScenarioRef",
    "SnnRunDocument",
    "StageTime",
    "TrialDocument",
    "document_model",
    "json_text",
    "load_object",
    "read_document",
    "read_json",
    "read_manifest",
    "read_model",
    "validate_document",
    "validation_message",
    "write_json",
    "write_manifest",
]
