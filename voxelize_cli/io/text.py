"""The encodings of text model files (OBJ, MTL): UTF-8 is what the readers read; UTF-16 with a byte order mark
(what Windows tools save as "Unicode") is turned into it, and UTF-16 without one is refused in one line."""

from __future__ import annotations

import codecs

from ..errors import ParseError

#: how much of a file's start tells UTF-16 without a byte order mark (every other byte zero) from UTF-8
_SNIFF_BYTES = 4096


def utf8_bytes(data: bytes, what: str) -> bytes:
    """`data` as UTF-8: UTF-16 LE or BE with a byte order mark decoded and encoded as UTF-8 (the mark dropped),
    anything else as it is.

    Raises
    ------
    ParseError
        For UTF-16 that does not decode, and for text that looks like UTF-16 without a byte order mark.
    """
    for mark, encoding in ((codecs.BOM_UTF16_LE, "utf-16-le"), (codecs.BOM_UTF16_BE, "utf-16-be")):
        if data.startswith(mark):
            try:
                return data[len(mark):].decode(encoding).encode("utf-8", "surrogateescape")
            except UnicodeDecodeError as err:
                raise ParseError(f"the {what} says it is {encoding.upper()} (its byte order mark) but byte "
                                 f"{err.start + len(mark)} is not; save it again as UTF-8") from None
    head = data[:_SNIFF_BYTES]
    if len(head) >= 4 and (head[1::2].count(0) > 0.9 * len(head[1::2]) or head[0::2].count(0) > 0.9 * len(head[0::2])):
        side = "LE" if head[1::2].count(0) > head[0::2].count(0) else "BE"
        raise ParseError(f"the {what} looks like UTF-16 {side} text without a byte order mark; "
                         "save it as UTF-8 (or as UTF-16 with its byte order mark)")
    return data
