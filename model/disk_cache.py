"""Per-user disk cache of tables that cost seconds to compute and are the same in every process.

The quadrotor's tracking-error bounds (model/controller.py tracking_error_bound: 700 simulated
flights under wind; model/vehicle.py leader_bound) were recomputed by every `ebca` command and
every sweep worker. They depend only on their arguments (the quadrotor parameters, the speed and
acceleration limits), on the code that computes them and on the numerical libraries, so a file
keyed by all of these is as good as recomputing:

* the key is a JSON document of the arguments, a digest of the source of every module of the
  model package (any change to the model's code recomputes: conservative, never stale) and the
  versions of Python, numpy, scipy, python-control and numba; the file name is its SHA-256;
* the file holds the key again beside the value, and is trusted only if it parses, its key equals
  the expected one exactly and the value decodes (else it is recomputed and rewritten);
* files are written atomically (a temporary file in the same folder, then os.replace), so a
  reader, another process of a sweep included, sees a whole file or none;
* at most MAX_FILES files are kept (the oldest written are removed first);
* the folder: $EBCA_CACHE_DIR if set, else platformdirs' user cache folder for "ebca" if that
  package is installed, else $XDG_CACHE_HOME/ebca or ~/.cache/ebca. EBCA_CACHE_DIR=off (or an
  unwritable folder) computes without the disk.

Floats are stored by repr (JSON), which round-trips every float64 exactly (-0.0, subnormals and
+-inf included; a nan stays a nan), so a cached value equals the computed one bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict, fields, is_dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, TypeVar

__all__ = ["cache_dir", "code_digest", "cache_key", "cached", "dataclass_codec", "params_args", "float_codec",
           "encode_array", "decode_array"]

T = TypeVar("T")
ENV = "EBCA_CACHE_DIR"
_MODEL_DIR = Path(__file__).resolve().parent


def cache_dir() -> Path | None:
    """The folder of the cache files (None: the disk cache is off)."""
    env = os.environ.get(ENV)
    if env is not None and env.strip():
        return None if env.strip().lower() in ("off", "0", "none") else Path(env).expanduser()
    try:  # pragma: no cover - depends on the installation
        import platformdirs

        return Path(platformdirs.user_cache_dir("ebca"))
    except ImportError:
        try:
            base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        except RuntimeError:  # no home folder to be found: no disk cache
            return None
        return Path(base) / "ebca"


@lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 of the source of every module of the model package (names and contents, sorted)."""
    h = hashlib.sha256()
    for path in sorted(_MODEL_DIR.glob("*.py")):
        h.update(path.name.encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


@lru_cache(maxsize=1)
def _library_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": sys.version.split()[0]}
    for dist in ("numpy", "scipy", "control", "numba"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:  # pragma: no cover
            out[dist] = "absent"
    return out


def cache_key(name: str, args: Any) -> dict:
    """The full key of table `name` computed from `args` (JSON-able: numbers, strings, lists)."""
    return {"table": name, "args": json.loads(json.dumps(args)), "code": code_digest(),
            "libraries": _library_versions()}


def _file_for(key: dict, folder: Path) -> Path:
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    return folder / f"{key['table']}-{digest[:40]}.json"


def _read(path: Path, key: dict, decode: Callable[[Any], T]) -> T | None:
    """The decoded value of path if it is whole and was written for exactly this key, else None."""
    try:
        doc = json.loads(path.read_text())
        if not isinstance(doc, dict) or doc.get("key") != key:
            return None
        return decode(doc["value"])
    except Exception:  # noqa: BLE001 - a corrupt or foreign file is recomputed, never trusted
        return None


def _write(path: Path, key: dict, value: Any) -> None:
    """Atomically: a temporary file in the same folder, then os.replace (whole file or none)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump({"key": key, "value": value}, fh)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        _prune(path.parent, keep=path)
    except OSError:  # an unwritable cache folder: the value is still returned, only not kept
        pass


MAX_FILES = 256  # every edit of the model's code (and every mutant of the mutation harness) is a new key


def _prune(folder: Path, keep: Path) -> None:
    """Remove the least recently written table files beyond MAX_FILES (never `keep`)."""
    files = [f for f in folder.glob("*-*.json") if f != keep]
    if len(files) < MAX_FILES:
        return
    files.sort(key=lambda f: f.stat().st_mtime)
    for f in files[: len(files) - MAX_FILES + 1]:
        f.unlink(missing_ok=True)


def cached(name: str, args: Any, compute: Callable[[], T], encode: Callable[[T], Any],
           decode: Callable[[Any], T]) -> T:
    """compute(), or its value from the disk cache when a whole file for exactly this key exists.

    encode(value) must be JSON-able and decode(encode(value)) must equal value; decode raises on
    anything malformed (then the file is ignored and rewritten)."""
    folder = cache_dir()
    if folder is None:
        return compute()
    key = cache_key(name, args)
    path = _file_for(key, folder)
    hit = _read(path, key, decode)
    if hit is not None:
        return hit
    value = compute()
    _write(path, key, encode(value))
    return value


# the field annotations a cached table may use (as written, `from __future__ import annotations`)
_FLOAT_TUPLES = ("tuple[float, ...]", "tuple[float, float]")


def _encode_field(kind: str, value: Any) -> Any:
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "str":
        return str(value)
    return [float(x) for x in value]


def _decode_field(kind: str, value: Any) -> Any:
    if kind == "float" and isinstance(value, float):
        return value
    if kind == "int" and isinstance(value, int) and not isinstance(value, bool):
        return value
    if kind == "str" and isinstance(value, str):
        return value
    if kind in _FLOAT_TUPLES and isinstance(value, list) and all(isinstance(x, float) for x in value):
        if kind == "tuple[float, float]" and len(value) != 2:
            raise ValueError("a pair expected")
        return tuple(value)
    raise ValueError(f"a {kind} expected, got {value!r}")


def dataclass_codec(cls: type) -> tuple[Callable[[Any], dict], Callable[[Any], Any]]:
    """(encode, decode) of a dataclass whose fields are floats, ints, strs and tuples of floats: decode
    accepts exactly the class's field names, each of its own type, and raises on anything else."""
    kinds = {f.name: str(f.type) for f in fields(cls)}
    bad = {n: k for n, k in kinds.items() if k not in ("float", "int", "str", *_FLOAT_TUPLES)}
    if bad:
        raise TypeError(f"{cls.__name__}: fields {bad} cannot be cached (float, int, str, float tuple only)")

    def encode(value: Any) -> dict:
        return {n: _encode_field(k, getattr(value, n)) for n, k in kinds.items()}

    def decode(doc: Any) -> Any:
        if not isinstance(doc, dict) or set(doc) != set(kinds):
            raise ValueError(f"{cls.__name__}: fields {sorted(kinds)} expected")
        return cls(**{n: _decode_field(k, doc[n]) for n, k in kinds.items()})

    return encode, decode


def float_codec() -> tuple[Callable[[float], float], Callable[[Any], float]]:
    """(encode, decode) of one float (a gain, a bound): decode accepts a JSON float only."""

    def decode(doc: Any) -> float:
        if not isinstance(doc, float):
            raise ValueError(f"a float expected, got {doc!r}")
        return doc

    return float, decode


def encode_array(a: Any) -> dict:
    """A float64 or complex128 array as JSON: dtype, shape and the flat real (and imaginary) parts."""
    import numpy as np

    arr = np.asarray(a)
    if arr.dtype not in (np.float64, np.complex128):
        raise TypeError(f"a float64 or complex128 array expected, got {arr.dtype}")
    doc = {"dtype": str(arr.dtype), "shape": list(arr.shape), "real": [float(x) for x in arr.real.ravel()]}
    if arr.dtype == np.complex128:
        doc["imag"] = [float(x) for x in arr.imag.ravel()]
    return doc


def decode_array(doc: Any) -> Any:
    """encode_array's inverse, bit for bit (the parts are set, never computed: -0.0 and inf stay);
    raises on anything malformed."""
    import numpy as np

    if not isinstance(doc, dict) or doc.get("dtype") not in ("float64", "complex128"):
        raise ValueError("an encoded float64 or complex128 array expected")
    shape = doc["shape"]
    if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise ValueError(f"a shape expected, got {shape!r}")
    parts = ("real", "imag") if doc["dtype"] == "complex128" else ("real",)
    if set(doc) != {"dtype", "shape", *parts}:
        raise ValueError(f"fields dtype, shape, {', '.join(parts)} expected")
    size = math.prod(shape)
    for part in parts:
        xs = doc[part]
        if not isinstance(xs, list) or len(xs) != size or not all(isinstance(x, float) for x in xs):
            raise ValueError(f"{part}: {size} floats expected")
    out = np.empty(size, dtype=doc["dtype"])
    if doc["dtype"] == "complex128":
        out.real = np.array(doc["real"], dtype=float)
        out.imag = np.array(doc["imag"], dtype=float)
    else:
        out[:] = np.array(doc["real"], dtype=float)
    return out.reshape(shape)


def params_args(params: Any) -> dict:
    """A dataclass of parameters (e.g. QuadrotorParams) as JSON-able key arguments, every field by name."""
    if not is_dataclass(params):
        raise TypeError("a dataclass of parameters expected")
    return json.loads(json.dumps(asdict(params), default=_jsonable))


def _jsonable(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"cannot key on {type(x).__name__}")
