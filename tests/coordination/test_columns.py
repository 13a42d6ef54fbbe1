"""Values as the run tables hold them."""

import base64
from datetime import UTC, datetime, timedelta, timezone

from robomorph.shared.coordination.columns import aware, clip, decode_picture


def test_a_naive_datetime_from_sqlite_is_read_as_utc():
    assert aware(datetime(2026, 1, 1, 12)) == datetime(2026, 1, 1, 12, tzinfo=UTC)


def test_an_aware_datetime_and_none_pass_through():
    other = datetime(2026, 1, 1, 12, tzinfo=timezone(timedelta(hours=2)))
    assert aware(other) is other and aware(None) is None


def test_text_is_clipped_to_its_column_and_none_stays_none():
    assert clip("abcdef", 3) == "abc" and clip("ab", 3) == "ab" and clip(None, 3) is None
    assert clip(12345, 2) == "12"  # a non-string from the wire is stored as its text


def test_a_broken_picture_decodes_to_none():
    assert decode_picture(base64.b64encode(b"\x89PNG").decode()) == b"\x89PNG"
    assert decode_picture("not base64!") is None
    assert decode_picture(None) is None
