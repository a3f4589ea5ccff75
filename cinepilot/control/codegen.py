"""Compiled solver code: the NLP's functions generated as C, compiled once, cached on disk.

CasADi's virtual machine evaluating the Hessian and Jacobians is most of a solve's time
(FIELD-NOTES); the same functions generated as C and compiled halve it. Compiling takes
seconds to a minute (longer horizons take longer), so it happens once per problem shape
and the shared library is kept in the platform's cache directory:

- ``$CINEPILOT_SOLVER_CACHE`` when set (tests, or a user who wants it elsewhere);
- else ``$CACHE_DIRECTORY`` (what systemd's ``CacheDirectory=`` sets for the service);
- else ``$XDG_CACHE_HOME/cinepilot``, default ``~/.cache/cinepilot``.

A library is keyed by everything that changes the generated code: a fingerprint of the
problem (shape and every setting that enters an expression, given by the caller), the
source of the modules that write the expressions, the CasADi version, the compiler (its
path and version line) and the flags. Builds are atomic (compiled to a temporary name,
then renamed) and serialised per key by a file lock, so two processes starting at once
compile it once and never load half a file.

Without a C compiler nothing is compiled: :func:`ensure_library` returns ``None`` and the
caller keeps the interpreted functions, saying so once.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

#: -O1 compiles in about half the time of -O2 on this generated code (straight-line
#: arithmetic, little for -O2 to add) and runs as fast within the noise.
DEFAULT_FLAGS: tuple[str, ...] = ("-O1", "-pipe")

#: Modules whose source writes the NLP's expressions (glob patterns below cinepilot/: a new
#: declaration in the problem package counts without a line here): an edit to any
#: invalidates the cache.
EXPRESSION_MODULES: tuple[str, ...] = (
    "control/problem/**/*.py",
    "control/fallback.py",
    "control/mpc.py",
    "control/rti.py",
    "control/solvers.py",
    "core/model.py",
    "core/costs.py",
    "core/camera.py",
    "core/geometry.py",
    "core/optics.py",
    "core/backend.py",
)


class CodegenError(RuntimeError):
    """The generated code could not be compiled or loaded."""


@dataclass(frozen=True)
class Compiler:
    path: str
    version: str
    flags: tuple[str, ...]


@dataclass(frozen=True)
class CompiledLibrary:
    """A shared library holding a solver's functions, and how it was obtained."""

    path: Path
    key: str
    #: True when this call compiled it; False when it was found in the cache.
    built: bool
    #: Seconds spent generating and compiling (0 when loaded from the cache).
    build_time_s: float


def cache_dir() -> Path:
    """Where compiled solvers live (see the module docstring for the order)."""
    explicit = os.environ.get("CINEPILOT_SOLVER_CACHE")
    if explicit:
        return Path(explicit)
    systemd = os.environ.get("CACHE_DIRECTORY")
    if systemd:
        # systemd joins several CacheDirectory= entries with ':'; the unit has one.
        return Path(systemd.split(":")[0])
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "cinepilot"


def find_compiler(flags: Iterable[str] = DEFAULT_FLAGS) -> Compiler | None:
    """The C compiler to use: ``$CC`` if set, else ``cc``, ``gcc`` or ``clang`` on PATH.

    ``CC=`` (empty) or a name that is not found means no compiler."""
    env = os.environ.get("CC")
    candidates = [env] if env is not None else ["cc", "gcc", "clang"]
    for name in candidates:
        if not name:
            continue
        path = shutil.which(name)
        if path is None:
            continue
        try:
            out = subprocess.run(
                [path, "--version"], capture_output=True, text=True, timeout=10, check=True
            )
        except (OSError, subprocess.SubprocessError):
            continue
        version = out.stdout.splitlines()[0] if out.stdout else path
        return Compiler(path, version, tuple(flags))
    return None


def source_digest() -> str:
    """Digest of the modules that write the expressions (:data:`EXPRESSION_MODULES`)."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pattern in EXPRESSION_MODULES:
        for path in sorted(root.glob(pattern)):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def library_key(fingerprint: dict[str, object], compiler: Compiler) -> str:
    material = {
        "problem": fingerprint,
        "source": source_digest(),
        "casadi": ca.CasadiMeta.version(),
        "compiler": [compiler.path, compiler.version],
        "flags": list(compiler.flags),
    }
    text = json.dumps(material, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def ensure_library(
    name: str,
    fingerprint: dict[str, object],
    generate: Callable[[str], None],
    compiler: Compiler | None,
    directory: Path | None = None,
    progress: Callable[[str], object] | None = None,
) -> CompiledLibrary | None:
    """The compiled library for ``fingerprint``: from the cache, else built now.

    ``generate(c_path)`` writes the C source to that path (see :func:`write_solver_source`).
    ``progress`` hears
    one line before a build starts. Returns ``None`` without a compiler; raises
    :class:`CodegenError` when compiling fails.
    """
    if compiler is None:
        return None
    directory = cache_dir() if directory is None else directory
    key = library_key(fingerprint, compiler)
    target = directory / f"{name}-{key}.so"
    if target.exists():
        return CompiledLibrary(target, key, built=False, build_time_s=0.0)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"cannot create the solver cache {directory}: {exc}") from exc
    lock_path = directory / f"{name}-{key}.lock"
    with open(lock_path, "w") as lock:
        # Another process may be compiling this very key: wait for it, then load its file.
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            if target.exists():
                return CompiledLibrary(target, key, built=False, build_time_s=0.0)
            if progress is not None:
                progress(f"compiling solver {name} ({key}) with {compiler.path} into {directory}")
            t0 = time.perf_counter()
            _build(name, generate, compiler, target)
            elapsed = time.perf_counter() - t0
            # What was built, with what and how long it took, beside the library.
            info = {"name": name, "key": key, "build_time_s": round(elapsed, 2),
                    "compiler": compiler.version, "flags": list(compiler.flags),
                    "problem": fingerprint}  # fmt: skip
            target.with_suffix(".json").write_text(json.dumps(info, indent=1, default=repr))
            return CompiledLibrary(target, key, built=True, build_time_s=elapsed)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
            lock_path.unlink(missing_ok=True)


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


#: What a build leaves while it runs: its source folder and its partial library.
_BUILD_LEFTOVER = re.compile(r"\.build-(\d+)-.*|\..*\.(\d+)\.tmp")


def _build_owner(path: Path) -> int | None:
    """The pid in a build's leftover name: ``.build-PID-*`` or ``.NAME.PID.tmp``."""
    m = _BUILD_LEFTOVER.fullmatch(path.name)
    return None if m is None else int(m.group(1) or m.group(2))


def sweep_stale_builds(directory: Path) -> list[Path]:
    """Remove what builds in ``directory`` left behind when their process died midway
    (a service stopped while it compiled): source folders and partial libraries whose
    process no longer runs. Returns what was removed."""
    removed = []
    for path in [*directory.glob(".build-*"), *directory.glob(".*.tmp")]:
        pid = _build_owner(path)
        if pid is None or pid == os.getpid() or _process_alive(pid):
            continue
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
        removed.append(path)
    return removed


def _build(name: str, generate: Callable[[str], None], compiler: Compiler, target: Path) -> None:
    sweep_stale_builds(target.parent)
    # The source is written beside the cache, not in /tmp: a build killed midway leaves
    # it where the next build sweeps it away.
    with tempfile.TemporaryDirectory(prefix=f".build-{os.getpid()}-", dir=target.parent) as tmp:
        source = Path(tmp) / f"{name}.c"
        generate(str(source))
        partial = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        cmd = [compiler.path, *compiler.flags, "-shared", "-fPIC", str(source), "-o", str(partial)]
        try:
            subprocess.run([*cmd, "-lm"], capture_output=True, text=True, check=True)
        except subprocess.CalledProcessError as exc:
            partial.unlink(missing_ok=True)
            raise CodegenError(
                f"{' '.join(cmd)} failed ({exc.returncode}): {exc.stderr[-2000:]}"
            ) from exc
        except OSError as exc:
            raise CodegenError(f"cannot run {compiler.path}: {exc}") from exc
        os.replace(partial, target)


def write_solver_source(solver: ca.Function, c_path: str) -> None:
    """Write the C source of every function ``solver`` evaluates (nlp_f, nlp_hess_l, ...)
    to ``c_path``, under the names ``nlpsol`` looks up when given the compiled library.

    A CodeGenerator with an explicit directory, not ``generate_dependencies``, which
    writes into the working directory (process-wide state, shared with other threads).
    """
    path = Path(c_path)
    cg = ca.CodeGenerator(path.name)
    cg.add(solver.oracle())  # "nlp": nlpsol checks the library by it
    for fname in solver.get_function():
        cg.add(solver.get_function(fname))
    cg.generate(str(path.parent) + os.sep)
