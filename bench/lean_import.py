"""python-can imported without its MDF support, for the commands that never read MDF through it.

``import can`` imports asammdf (and with it pandas) for python-can's ``MF4Reader`` and
``MF4Writer``: 0.44 s of the CLI's start-up on this project's reference machine, paid by every
``run``, ``plant`` and ``ecu`` process though none of them uses those classes (a run writes its
``bus.mf4`` through :mod:`bench.mf4`, in a child process when this one has no asammdf:
:mod:`bench.mf4_process`). python-can treats asammdf as optional: while ``can`` is imported here,
``import asammdf`` fails, python-can's MDF classes are marked unavailable in this process, and
asammdf itself can be imported later as usual. ``report`` and ``export``, which read and write
MDF through python-can, import it whole.
"""

from __future__ import annotations

import sys

#: the commands that read or write MDF through python-can's own classes
NEEDS_PYTHON_CAN_MDF = frozenset({"report", "export"})


class _NoAsammdf:
    """A meta path finder (importlib.abc's protocol; its module costs start-up time) that refuses asammdf."""

    def find_spec(self, name, path=None, target=None):
        if name == "asammdf" or name.startswith("asammdf."):
            raise ModuleNotFoundError(f"{name} is left out of python-can's import (bench.lean_import)", name=name)
        return None


def import_can_without_mdf() -> None:
    """Import python-can, with its MDF classes marked unavailable (a no-op if ``can`` is already imported)."""
    if "can" in sys.modules:
        return
    finder = _NoAsammdf()
    sys.meta_path.insert(0, finder)
    try:
        import can  # noqa: F401
    finally:
        sys.meta_path.remove(finder)


def prepare(argv: list[str]) -> None:
    """What the CLI does first: python-can without MDF unless the command line's subcommand needs it."""
    command = next((word for word in argv if not word.startswith("-")), None)  # as bench.cli finds it
    if command not in NEEDS_PYTHON_CAN_MDF:
        import_can_without_mdf()
