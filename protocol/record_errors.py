"""Typed errors of the payload decoders: every decode failure is one of these (never a bare ValueError)."""
from __future__ import annotations


class RecordError(ValueError):
    """A payload that must not be used: every decode failure is one of the subclasses."""


class RecordTruncatedError(RecordError):
    """Fewer bytes than the framing announces (an interrupted write or transfer)."""


class RecordCorruptError(RecordError):
    """Bad magic, trailing bytes or a checksum mismatch."""


class RecordVersionError(RecordError):
    """A schema version this code does not know."""


class RecordSchemaError(RecordError):
    """Well-framed but invalid content: missing fields, wrong lengths, non-finite values."""


class RecordSignatureError(RecordError):
    """A record that is unsigned, signed with another key, or whose signature does not verify."""


ERRORS_BY_NAME: dict[str, type[RecordError]] = {
    cls.__name__: cls for cls in (RecordTruncatedError, RecordCorruptError, RecordVersionError, RecordSchemaError,
                                  RecordSignatureError)}
