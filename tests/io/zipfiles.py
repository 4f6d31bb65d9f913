"""Zip archives made by the tests (the oracle of the zip readers is Python's zipfile)."""

from __future__ import annotations

import io
import zipfile


def zip_bytes(files: dict[str, str | bytes]) -> bytes:
    """A deflated zip holding ``files`` (member name -> its text or bytes)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, content in files.items():
            zf.writestr(name, content)
    return buf.getvalue()
