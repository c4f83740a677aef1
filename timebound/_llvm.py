"""Find a libLLVM that Dr.Jit's LLVM backend accepts, before Dr.Jit loads one.

Dr.Jit 1.5 needs LLVM 17 or newer: with 15 or 16 it aborts the process inside
code generation, and it refuses 14. Left to itself it may pick whichever
``libLLVM.so`` the loader finds first, so ``import timebound`` chooses the
newest suitable library and points ``DRJIT_LIBLLVM_PATH`` at it.

This module uses the standard library only, so that the set-up scripts can run
it with the system Python before any virtual environment exists::

    python3 timebound/_llvm.py --ensure   # install Debian's libllvm19 if needed
"""

from __future__ import annotations

import glob
import os
import re
import subprocess
import sys

MIN_VERSION = 17
DEBIAN_PACKAGE = "libllvm19"

_SEARCH_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/usr/lib/llvm-*/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
)
_NAME_PATTERNS = ("libLLVM-*.so*", "libLLVM.so.*", "libLLVM.dylib", "libLLVM-*.dylib")
_VERSION_IN_NAME = re.compile(r"libLLVM[-.](?:so\.)?(\d+)")
_VERSION_IN_DIR = re.compile(r"llvm-(\d+)")


class LLVMNotFoundError(ImportError):
    """No libLLVM usable by Dr.Jit (17 or newer) is installed."""


def library_version(path: str) -> int | None:
    """Major LLVM version of a library file, read from its name or folder."""
    name = os.path.basename(path)
    match = _VERSION_IN_NAME.search(name)
    if match:
        return int(match.group(1))
    match = _VERSION_IN_DIR.search(path)
    return int(match.group(1)) if match else None


def installed_libraries() -> dict[str, int | None]:
    """Every libLLVM file found in the usual places, with its major version."""
    found: dict[str, int | None] = {}
    for pattern_dir in _SEARCH_DIRS:
        for directory in glob.glob(pattern_dir):
            for pattern in _NAME_PATTERNS:
                for path in sorted(glob.glob(os.path.join(directory, pattern))):
                    real = os.path.realpath(path)
                    if os.path.isfile(real) and real not in found:
                        found[real] = library_version(path)
    return found


def newest_suitable(found: dict[str, int | None]) -> str | None:
    """The path of the newest library with version >= MIN_VERSION, if any."""
    suitable = [(v, p) for p, v in found.items() if v is not None and v >= MIN_VERSION]
    return max(suitable)[1] if suitable else None


def install_hint() -> str:
    return (
        f"Dr.Jit's LLVM backend needs libLLVM {MIN_VERSION} or newer "
        f"(LLVM 15 and 16 abort inside Dr.Jit, 14 is refused). On Debian or "
        f"Ubuntu: `sudo apt-get install {DEBIAN_PACKAGE}`; elsewhere install "
        f"LLVM {MIN_VERSION}+ and set DRJIT_LIBLLVM_PATH to its libLLVM file."
    )


def _describe(found: dict[str, int | None]) -> str:
    if not found:
        return "no libLLVM was found"
    return "found: " + ", ".join(f"{p} (LLVM {v or '?'})" for p, v in sorted(found.items()))


def configure() -> str:
    """Point DRJIT_LIBLLVM_PATH at a suitable libLLVM and return its path.

    A path the user set is kept, but refused if its name shows a version
    Dr.Jit would crash on.
    """
    user_path = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user_path:
        version = library_version(os.path.realpath(user_path)) or library_version(user_path)
        if not os.path.exists(user_path):
            raise LLVMNotFoundError(
                f"DRJIT_LIBLLVM_PATH={user_path} does not exist. " + install_hint())
        if version is not None and version < MIN_VERSION:
            raise LLVMNotFoundError(
                f"DRJIT_LIBLLVM_PATH={user_path} is LLVM {version}. " + install_hint())
        return user_path
    found = installed_libraries()
    path = newest_suitable(found)
    if path is None:
        raise LLVMNotFoundError(f"{install_hint()} ({_describe(found)})")
    os.environ["DRJIT_LIBLLVM_PATH"] = path
    return path


def ensure() -> int:
    """Set-up step: install Debian's libLLVM when run as root, else explain."""
    found = installed_libraries()
    path = newest_suitable(found)
    if path:
        print(f"libLLVM: {path}")
        return 0
    if os.name == "posix" and os.geteuid() == 0 and _has("apt-get"):
        print(f"libLLVM {MIN_VERSION}+ missing ({_describe(found)}); "
              f"installing {DEBIAN_PACKAGE} with apt-get")
        env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
        subprocess.run(["apt-get", "update", "-qq"], check=False, env=env)
        done = subprocess.run(["apt-get", "install", "-y", "-qq", DEBIAN_PACKAGE], env=env)
        path = newest_suitable(installed_libraries())
        if done.returncode == 0 and path:
            print(f"libLLVM: {path}")
            return 0
    print(f"error: {install_hint()} ({_describe(found)})", file=sys.stderr)
    return 1


def _has(program: str) -> bool:
    return any(os.access(os.path.join(d, program), os.X_OK)
               for d in os.environ.get("PATH", "").split(os.pathsep))


if __name__ == "__main__":
    if sys.argv[1:] == ["--ensure"]:
        sys.exit(ensure())
    print(configure())
