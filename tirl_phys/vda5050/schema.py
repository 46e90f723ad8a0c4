"""Validation of VDA 5050 messages against the shipped JSON schemas (draft 2020-12), both directions.

Two validators of the same schema: jsonschema-rs (compiled in Rust, ~100 us for an order where the reference
``jsonschema`` takes tens of ms: 64 vehicles publish hundreds of messages a second, each checked on both sides)
says whether a message is valid; for one that is not, ``jsonschema`` finds the most relevant failure and its path.
``check(message, topic, version, vehicle)`` raises :class:`MessageError` (an :class:`~tirl_phys.errors.InputError`,
so the CLI prints one line and exits 2) naming the topic, the field at fault (a JSON path such as
``nodes[2].nodePosition.x``) and the vehicle; ``problems(...)`` lists every failure instead.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import jsonschema_rs
from jsonschema import Draft202012Validator
from jsonschema.exceptions import ValidationError, best_match

from ..errors import InputError

SCHEMA_DIR = Path(__file__).parent / "schemas"
VERSIONS = ("2.1.0", "3.0.0")
DEFAULT_VERSION = "2.1.0"
TOPICS = ("order", "instantActions", "state", "visualization", "connection", "factsheet")


class MessageError(InputError):
    """A message that fails its schema (or is no JSON object): ``topic``, ``field`` and ``vehicle`` name it."""

    def __init__(self, topic: str, field: str, vehicle: str, reason: str):
        super().__init__(f"VDA 5050 {topic} of vehicle {vehicle}: field {field}: {reason}")
        self.topic, self.field, self.vehicle, self.reason = topic, field, vehicle, reason


def check_version(version: str) -> str:
    if version not in VERSIONS:
        raise InputError(f"--vda-version: unknown VDA 5050 version {version!r} (shipped: {', '.join(VERSIONS)})")
    return version


@functools.cache
def fast_validator(version: str, topic: str):
    """The jsonschema-rs validator of one topic's schema (cached): ``is_valid(message)``."""
    validator(version, topic)  # the same checks of version and topic, and the schema itself
    return jsonschema_rs.validator_for(json.loads((SCHEMA_DIR / version / f"{topic}.schema").read_text("utf-8")))


@functools.cache
def validator(version: str, topic: str) -> Draft202012Validator:
    """The compiled validator of one topic's schema (cached; the schema files ship with the package)."""
    check_version(version)
    if topic not in TOPICS:
        raise InputError(f"unknown VDA 5050 topic {topic!r} (known: {', '.join(TOPICS)})")
    path = SCHEMA_DIR / version / f"{topic}.schema"
    schema = json.loads(path.read_text(encoding="utf-8"))
    Draft202012Validator.check_schema(schema)
    return Draft202012Validator(schema)


def field_path(error: ValidationError) -> str:
    """``nodes[2].nodePosition.x``; for a missing property the property itself; ``(message)`` for the root."""
    parts = ""
    for p in error.absolute_path:
        parts += f"[{p}]" if isinstance(p, int) else (f".{p}" if parts else str(p))
    if error.validator == "required" and isinstance(error.instance, dict):
        missing = next((k for k in error.validator_value if k not in error.instance), None)
        if missing is not None:
            parts = f"{parts}.{missing}" if parts else missing
    return parts or "(message)"


def problems(message, topic: str, version: str) -> list[tuple[str, str]]:
    """Every schema failure as (field, reason), sorted by field; empty when the message is valid."""
    errs = validator(version, topic).iter_errors(message)
    return sorted((field_path(e), e.message) for e in errs)


def check(message, topic: str, version: str, vehicle: str) -> dict:
    """``message`` itself when it validates; otherwise :class:`MessageError` for its most relevant failure."""
    if not isinstance(message, dict):
        raise MessageError(topic, "(message)", vehicle, f"expected a JSON object, got {type(message).__name__}")
    if fast_validator(version, topic).is_valid(message):
        return message
    err = best_match(validator(version, topic).iter_errors(message))
    if err is not None:
        raise MessageError(topic, field_path(err), vehicle, err.message)
    return message


def parse(payload: bytes | str, topic: str, version: str, vehicle: str) -> dict:
    """Decode and validate an MQTT payload (bytes of UTF-8 JSON)."""
    try:
        message = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise MessageError(topic, "(message)", vehicle, f"not JSON ({exc})") from None
    return check(message, topic, version, vehicle)
