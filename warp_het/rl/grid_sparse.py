"""The C++ kernel of the "set_cells" first layer (grid_sparse.cpp), built once per machine.

`extension()` JIT-builds grid_sparse.cpp with torch.utils.cpp_extension (g++, ninja, OpenMP
through ATen's parallel_for, -O3 -march=native) into torch's extension cache
(~/.cache/torch_extensions, or $TORCH_EXTENSIONS_DIR) and loads it. The module name carries a
hash of the source, the build flags, the CPU model and its flags, torch's version and the C++
compiler (`$CXX`, else `c++`, with its `--version` line), so a machine with another CPU (a shared
home or a copied cache) builds its own binary instead of loading one for instructions it may lack,
and a torch upgrade (whose C++ headers and ABI the binary is built against) or another compiler
rebuilds it instead of loading a stale one.
Concurrent first calls (pytest-xdist workers, runner processes) are safe: torch's build takes
a file lock in the build directory, one process compiles and the others wait, then load it.
Where the build fails (no compiler, no ninja, an error) it returns None after one warning, and
the layer falls back to a torch method (`grid_input.resolve_grid_layer`).

Pure torch (never imports warp).
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

from warp_het.code_version import compiler
from warp_het.cpus import cpu_signature

SOURCE = Path(__file__).with_name("grid_sparse.cpp")
FLAGS = ("-O3", "-march=native", "-fopenmp")
_loaded: list = []
"""[module or None] once `extension()` has been called in this process."""


def torch_version() -> str:
    """torch's version and the commit it was built from (the headers and ABI the kernel builds against)."""
    import torch

    return f"{torch.__version__} {getattr(torch.version, 'git_version', '')}".strip()


def extension_name() -> str:
    """warp_het_grid_sparse_<hash of the source, the flags, the CPU, torch's version and the compiler>."""
    digest = hashlib.sha256()
    for part in (SOURCE.read_bytes(), " ".join(FLAGS), cpu_signature(), torch_version(), compiler()):
        digest.update(part if isinstance(part, bytes) else part.encode())
        digest.update(b"\0")
    return f"warp_het_grid_sparse_{digest.hexdigest()[:16]}"


def extension():
    """The built kernel module, or None (after one warning) where it cannot be built here."""
    if not _loaded:
        _loaded.append(_build())
    return _loaded[0]


def _build():
    try:
        from torch.utils import cpp_extension

        return cpp_extension.load(name=extension_name(), sources=[str(SOURCE)], extra_cflags=list(FLAGS),
                                  extra_ldflags=["-fopenmp"], verbose=False)
    except Exception as error:  # no compiler or ninja, a compile error, an unwritable cache, ...
        reason = " ".join(str(error).split())[:160] or type(error).__name__
        warnings.warn(f"warp_het: the set_cells grid layer's C++ kernel did not build ({reason}); the first layer "
                      f"uses the torch method dense_by_tag instead", RuntimeWarning, stacklevel=3)
        return None
