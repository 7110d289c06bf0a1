"""Compile a CasADi Function to a shared library once, and reuse it on every later start.

The cache key is the SHA-256 of the generated C source, which embeds the model, the
weights, bounds and horizon (they are constants in the code) and the CasADi version that
wrote it: any change in model, config or code gives a new key, and an unchanged problem
finds its library again without compiling. Concurrent starts (a fleet) serialise on a
file lock, so one process compiles and the others load its result.

Location: $OFFBOARD_NMPC_CACHE, else $XDG_CACHE_HOME/offboard-nmpc, else ~/.cache/offboard-nmpc.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca

CFLAGS = ("-O2", "-fPIC", "-shared")


class CodegenError(RuntimeError):
    """No C compiler, or compiling the generated code failed."""


def cache_root() -> Path:
    env = os.environ.get("OFFBOARD_NMPC_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "offboard-nmpc"


def compiled(fns: list[ca.Function], name: str, cache_dir: str | Path | None = None) -> tuple[list[ca.Function], dict]:
    """Compile `fns` into one library `name`.so; return (the loaded Functions, build info:
    key, library path, cached, generate_s, compile_s)."""
    started = time.perf_counter()
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    with tempfile.TemporaryDirectory(prefix="offboard-cg-") as tmp:
        c_file = Path(tmp) / f"{name}.c"
        cg = ca.CodeGenerator(c_file.name, {"with_header": False})
        for fn in fns:
            cg.add(fn)
        source = cg.dump()
        generate_s = time.perf_counter() - started
        key = hashlib.sha256(("|".join(CFLAGS) + ca.__version__ + source).encode()).hexdigest()[:20]
        target_dir = root / key
        library = target_dir / f"{name}.so"
        info = {
            "key": key,
            "library": str(library),
            "generate_s": round(generate_s, 3),
            "cached": True,
            "compile_s": 0.0,
        }
        if not library.exists():
            target_dir.mkdir(parents=True, exist_ok=True)
            with open(target_dir / ".lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                try:
                    if not library.exists():  # another process may have built it meanwhile
                        info["cached"] = False
                        info["compile_s"] = round(_compile(source, c_file, library), 3)
                finally:
                    fcntl.flock(lock, fcntl.LOCK_UN)
    return [ca.external(fn.name(), str(library)) for fn in fns], info


def _compile(source: str, c_file: Path, library: Path) -> float:
    compiler = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")
    if compiler is None:
        raise CodegenError("no C compiler found (set CC, or choose a solver without -jit)")
    c_file.write_text(source)
    tmp_lib = library.with_name(f".{library.name}.{os.getpid()}.tmp")
    started = time.perf_counter()
    proc = subprocess.run([compiler, *CFLAGS, str(c_file), "-o", str(tmp_lib), "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        tmp_lib.unlink(missing_ok=True)
        raise CodegenError(f"compiling {c_file.name} failed: {proc.stderr.strip()[:2000]}")
    os.replace(tmp_lib, library)
    return time.perf_counter() - started
