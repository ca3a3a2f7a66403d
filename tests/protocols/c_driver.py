"""Build and run a firmware C test driver: the system compiler, with ASan/UBSan where it has them.

Shared by the C tests of the codec (``vector_driver.c``) and of signing (``sign_driver.c``): each
driver reads commands on stdin, one per line, and prints one answer per line.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path

import pytest

from protocols import generate

C_DIR = generate.C_DIR
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O1", "-g"]
SANITIZERS = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all"]


def _compile(
    cc: str, sources: list[str], out: Path, flags: list[str], libs: list[str], sanitize: bool
) -> bool:
    cmd = [
        cc,
        *flags,
        *(SANITIZERS if sanitize else []),
        f"-I{C_DIR}",
        *(str(C_DIR / s) for s in sources),
        *libs,
        "-o",
        str(out),
    ]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if result.returncode != 0 and not sanitize:
        pytest.fail(f"C code does not compile:\n{result.stderr}")
    return result.returncode == 0


def build_driver(
    out: Path, sources: list[str], *, extra_flags: tuple[str, ...] = (), libs: tuple[str, ...] = ()
) -> Callable[[list[str]], list[str]]:
    """Compile ``sources`` (names under protocols/c/) into ``out``; return a function that runs
    the driver on a list of command lines and returns its output lines (exit code 0 asserted).
    Skips the test when there is no C compiler on PATH."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc, gcc, clang) on PATH")
    flags = FLAGS + list(extra_flags)
    if not _compile(
        cc, sources, out, flags, list(libs), sanitize=True
    ):  # sanitizers when the toolchain has them
        _compile(cc, sources, out, flags, list(libs), sanitize=False)

    def run(commands: list[str]) -> list[str]:
        result = subprocess.run(
            [str(out)], input="\n".join(commands) + "\n", capture_output=True, text=True, timeout=120
        )
        assert result.returncode == 0, result.stderr
        return result.stdout.splitlines()

    return run
