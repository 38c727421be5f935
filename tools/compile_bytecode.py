"""Write the bytecode of the project's packages (``__pycache__/*.pyc``), as a first import would.

Python compiles a module's source at every import when it finds no up-to-date ``.pyc``, and it
writes none when ``PYTHONDONTWRITEBYTECODE`` is set: on such a machine every process of the bench
compiles the whole project again (0.3-0.5 s of CPU for ``clutch-bench run --help`` here, about ten
times that in the vcan tier's virtual machine, which cannot write to the checkout at all). An
installed package has its bytecode from pip; the checkout gets it from this script, which ``make``
runs before the tests, the benchmarks and the demo (a no-op, 40 ms, when nothing changed).

Python checks each file against its source's modification time and size, so a stale ``.pyc`` is
never used. Prints the number of packages compiled; exits 1 when a module does not compile.
"""

import compileall
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
#: the packages pyproject.toml installs ([tool.setuptools.packages.find]) that hold Python modules
PACKAGES = ("bench", "hil_common", "plant_emulator", "soft_ecu", "clutch_physics")


def compile_project(root: pathlib.Path = ROOT) -> bool:
    """Compile every module of :data:`PACKAGES` under ``root``; False when one does not compile."""
    return all(compileall.compile_dir(str(root / name), quiet=1) for name in PACKAGES)


if __name__ == "__main__":
    ok = compile_project()
    print(f"bytecode of {len(PACKAGES)} packages {'written' if ok else 'NOT written: a module does not compile'}")
    sys.exit(0 if ok else 1)
