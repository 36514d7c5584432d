"""One exception tree for the whole project."""

from __future__ import annotations


class StewartError(Exception):
    """Base of every error stewart-hil raises on purpose."""


class ConfigError(StewartError):
    """A configuration file or override is wrong. The message is one line naming the file and key."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.detail = message
        text = f"{source}: {key}: {message}" if key else f"{source}: {message}"
        # always one line, whatever a hostile file put into a key or value
        super().__init__(text.replace("\r", "\\r").replace("\n", "\\n"))


class CommsError(StewartError):
    """The CAN link or a node did not behave as the protocol requires."""


class CommsTimeout(CommsError, TimeoutError):
    """A node did not answer in time."""


class DriveFault(StewartError):
    """A drive reported a fault (EMCY or statusword)."""

    def __init__(self, node: int, code: int, message: str) -> None:
        self.node = node
        self.code = code
        super().__init__(f"node {node}: fault 0x{code:04X}: {message}")
