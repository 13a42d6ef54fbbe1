"""Values as the run tables hold them: UTC datetimes, text within its column's limit,
pictures and videos decoded from the base64 they travel as."""

from __future__ import annotations

import base64
import binascii
from datetime import UTC, datetime


def aware(dt: datetime | None) -> datetime | None:
    """SQLite returns naive datetimes; everything here is UTC."""
    if dt is None or dt.tzinfo is not None:
        return dt
    return dt.replace(tzinfo=UTC)


def clip(text: str | None, limit: int) -> str | None:
    return None if text is None else str(text)[:limit]


def decode_picture(data: str) -> bytes | None:
    try:
        return base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError, TypeError):
        return None  # a broken picture is no reason to lose a result
