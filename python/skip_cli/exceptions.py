"""The exceptions skip-cli raises for bad parameters and bad data.

Every one is a ``ValueError``; the Rust core's errors arrive as :class:`ParameterError` or
:class:`DataError`.
"""

from skip_cli._msk import DataError, ParameterError, SkipError

__all__ = ["DataError", "ParameterError", "SkipError"]
