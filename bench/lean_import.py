"""python-can and numba imported without the optional packages they load for classes this command never uses.

- ``import can`` imports asammdf (and with it pandas) for python-can's ``MF4Reader`` and
  ``MF4Writer``: 0.44 s of the CLI's start-up on this project's reference machine, paid by every
  ``run``, ``plant`` and ``ecu`` process though none of them uses those classes (a run writes its
  ``bus.mf4`` through :mod:`bench.mf4`, in a child process when this one has no asammdf:
  :mod:`bench.mf4_process`). python-can treats asammdf as optional: while ``can`` is imported here,
  ``import asammdf`` fails, python-can's MDF classes are marked unavailable in this process, and
  asammdf itself can be imported later as usual. ``report`` and ``export``, which read and write
  MDF through python-can, import it whole.
- numba's CPU target, loaded at a process's first compiled call, imports ``numba.np.arraymath``,
  which imports scipy.linalg (0.13-0.2 s here) only to learn whether its ``np.cov``, ``np.corrcoef``
  and ``np.convolve`` may call BLAS for their inner products; without scipy they use numba's own
  loop. No kernel of this project calls them, or any BLAS or LAPACK function, and nothing else in
  a node process needs scipy (the pipeline is discretised in closed form). So the commands that run
  nodes load that module up front with scipy refused; scipy stays importable afterwards, and
  numba's ``np.linalg`` functions import it when they are compiled.
- asammdf imports pandas, which imports pyarrow when it is installed (the ``parquet`` extra):
  0.06-0.09 s of the MF4 child's start-up (:mod:`bench.mf4_process`), which appends records and
  saves a file and never makes a pandas object, let alone an Arrow one. The child imports asammdf
  with pyarrow refused; pandas treats pyarrow as optional.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager

from bench.prestart import HELP_OPTIONS, command_of

#: the commands that read or write MDF through python-can's own classes
NEEDS_PYTHON_CAN_MDF = frozenset({"report", "export"})
#: the commands whose process runs nodes, and with them numba's kernels
RUNS_KERNELS = frozenset({"run", "plant", "ecu"})


class _Refuse:
    """A meta path finder (importlib.abc's protocol; its module costs start-up time) that refuses a package."""

    def __init__(self, package: str, importer: str):
        self.package, self.importer = package, importer

    def find_spec(self, name, path=None, target=None):
        if name == self.package or name.startswith(self.package + "."):
            raise ModuleNotFoundError(f"{name} is left out of {self.importer}'s import (bench.lean_import)",
                                      name=name)
        return None


@contextmanager
def _refused(package: str, importer: str):
    finder = _Refuse(package, importer)
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)


def import_can_without_mdf() -> None:
    """Import python-can, with its MDF classes marked unavailable (a no-op if ``can`` is already imported)."""
    if "can" in sys.modules:
        return
    with _refused("asammdf", "python-can"):
        import can  # noqa: F401


def load_numba_target_without_scipy() -> None:
    """Load numba's array library with scipy refused (a no-op once either is loaded: see the module's text)."""
    if "numba.np.arraymath" in sys.modules or "scipy" in sys.modules:
        return
    with _refused("scipy", "numba's CPU target"):
        import numba.np.arraymath  # noqa: F401


def import_asammdf_without_pyarrow() -> None:
    """Import asammdf with pyarrow refused (where pandas is loaded already, it has decided); ImportError
    without asammdf."""
    with _refused("pyarrow", "pandas"):
        import asammdf  # noqa: F401


def prepare(argv: list[str]) -> None:
    """What the CLI does first: python-can without MDF unless the command line's subcommand needs it,
    and for a command that runs nodes, numba's CPU target without scipy."""
    command = command_of(argv)
    if command not in NEEDS_PYTHON_CAN_MDF:
        import_can_without_mdf()
    if command in RUNS_KERNELS and not HELP_OPTIONS.intersection(argv):
        load_numba_target_without_scipy()
