"""Exception tree of the bench (after python-can's ``can/exceptions.py``).

::

    BenchError
     +-- ConfigError            bad configuration, scenario or option
     +-- CodecError
     |    +-- EncodeError       a value out of its signal's range, an unknown signal
     |    +-- DecodeError       a frame that cannot be decoded
     +-- E2EError               misuse of E2E protection (not a detected frame error)
     +-- NodeFailure            a node died or fell silent
     +-- BenchTimeoutError      (also a TimeoutError) a lockstep answer that never came
"""


class BenchError(Exception):
    """Base class of every error the bench raises on purpose."""


class ConfigError(BenchError, ValueError):
    """A configuration value, scenario key or command-line option is not acceptable."""


class CodecError(BenchError):
    """Encoding or decoding a frame failed."""


class EncodeError(CodecError, ValueError):
    """A signal value cannot be encoded (out of range, unknown, missing)."""


class DecodeError(CodecError):
    """A frame cannot be decoded."""


class E2EError(BenchError):
    """E2E protection was configured or used wrongly."""


class NodeFailure(BenchError):
    """A node stopped, crashed or fell silent."""


class BenchTimeoutError(BenchError, TimeoutError):
    """An expected frame (for example a lockstep acknowledgement) did not arrive in time."""
