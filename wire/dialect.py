"""aerotool's MAVLink 2 dialect: common.xml + TOOL_WRENCH (id 60150), generated once into a cache.

`mav = dialect.module()`, then `mav.MAVLink(...)`, `mav.MAVLINK_MSG_ID_TOOL_WRENCH`, ...
Where and how it is generated: docs/DEVNOTES.md "wire/"; the contract: docs/WIRE.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path

__all__ = ["module", "XML_PATH", "TOOL_WRENCH_ID"]

XML_PATH = Path(__file__).resolve().parent / "dialect" / "aerotool.xml"
TOOL_WRENCH_ID = 60150
_MODULE_NAME = "aerotool_mavlink"
_cached = None


def _cache_root() -> Path:
    if os.environ.get("AEROTOOL_CACHE"):
        return Path(os.environ["AEROTOOL_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "aerotool"


def _generate(target: Path) -> None:
    import pymavlink
    from pymavlink.generator import mavgen

    v20 = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20"
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".gen-", dir=target.parent))
    try:
        for inc in ("common.xml", "standard.xml", "minimal.xml"):
            shutil.copy(v20 / inc, tmp / inc)
        shutil.copy(XML_PATH, tmp / "aerotool.xml")
        opts = mavgen.Opts(output=str(tmp / f"{_MODULE_NAME}.py"), wire_protocol="2.0",
                           language="Python3", validate=False)
        chatter = io.StringIO()  # mavgen narrates every step on stdout
        with contextlib.redirect_stdout(chatter), contextlib.redirect_stderr(chatter):
            ok = mavgen.mavgen(opts, [str(tmp / "aerotool.xml")])
        if ok is False or not (tmp / f"{_MODULE_NAME}.py").exists():
            raise RuntimeError("mavgen failed to generate the aerotool dialect")
        try:
            os.rename(tmp, target)
        except OSError:
            if not target.exists():
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _ensure_bytecode(path: Path) -> None:
    """Write the generated module's bytecode next to it (in the cache folder) once, even under
    PYTHONDONTWRITEBYTECODE: compiling the 1.8 MB module costs every process ~0.3 s and ~60 MB of
    peak memory, loading its bytecode ~30 ms and ~12 MB (issue 6: start-up, RSS). py_compile
    writes atomically, so processes starting together are safe; a failure only costs speed."""
    import py_compile

    pyc = importlib.util.cache_from_source(str(path))
    if not os.path.exists(pyc):
        try:
            py_compile.compile(str(path), cfile=pyc, doraise=True)
        except (OSError, py_compile.PyCompileError):
            pass


def module():
    """The generated dialect module (cached per process)."""
    global _cached
    if _cached is not None:
        return _cached
    import pymavlink

    version = getattr(pymavlink, "__version__", "unknown").encode()
    key = hashlib.sha256(XML_PATH.read_bytes() + version)
    folder = _cache_root() / f"dialect-{key.hexdigest()[:16]}"
    path = folder / f"{_MODULE_NAME}.py"
    if not path.exists():
        _generate(folder)
    _ensure_bytecode(path)
    spec = importlib.util.spec_from_file_location(_MODULE_NAME, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[_MODULE_NAME] = mod
    spec.loader.exec_module(mod)
    _cached = mod
    return mod
