"""OpenFOAM files: dictionaries, volume fields and polyMesh lists, through foamlib.

foamlib does the parsing and writing (ASCII and binary). Two guards are added here:
a scalar list of length 3, 6 or 9 is written by foamlib as a uniform vector/tensor
(a known fault), so such fields are written with an explicit ``List<scalar>``; and every
read is checked (shape, finiteness) so that a bad file gives one clear message.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
from foamlib import FoamFieldFile, FoamFile

from ergosearch.domain.terms import CaseFileError

__all__ = [
    "CaseFileError",
    "read_dict",
    "write_dict",
    "read_field",
    "write_field",
    "read_list",
    "write_list",
]

_AMBIGUOUS_LENGTHS = (3, 6, 9)


def _header(fmt: str, cls: str, obj: str, location: str | None = None, note: str | None = None) -> dict:
    head: dict[str, Any] = {"version": 2.0, "format": fmt, "class": cls}
    if location:
        head["location"] = f'"{location}"'
    if note:
        head["note"] = f'"{note}"'
    head["object"] = obj
    return head


def write_dict(path: str | Path, obj: str, entries: dict[str, Any], cls: str = "dictionary",
               location: str | None = None) -> None:
    """Write an OpenFOAM dictionary file (ASCII) with a FoamFile header."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    f = FoamFile(path)
    with f:
        f["FoamFile"] = _header("ascii", cls, obj, location)
        for key, value in entries.items():
            f[key] = value


def read_dict(path: str | Path) -> dict[str, Any]:
    """Read an OpenFOAM dictionary file into plain Python values (without the header)."""
    path = Path(path)
    if not path.is_file():
        raise CaseFileError(f"{path}: file is missing")
    _refuse_directives(path, _read_bytes(path))
    try:
        data = FoamFile(path).as_dict()
    except Exception as exc:  # foamlib raises several parse errors
        raise CaseFileError(f"{path}: not a readable OpenFOAM dictionary ({_first_line(exc)})") from None
    data.pop("FoamFile", None)
    return data


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except IsADirectoryError:
        raise CaseFileError(f"{path}: is a folder, not a file") from None
    except OSError as exc:
        raise CaseFileError(f"{path}: cannot be read ({exc.strerror})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def write_field(path: str | Path, values: np.ndarray, boundary: dict[str, dict[str, Any]],
                dimensions: list[int], binary: bool = True, location: str | None = None) -> None:
    """Write a volScalarField ((n,) values) or volVectorField ((n,3) values) with its boundaryField."""
    path = Path(path)
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        cls = "volScalarField"
    elif values.ndim == 2 and values.shape[1] == 3:
        cls = "volVectorField"
    else:
        raise ValueError(f"{path}: field values must be (n,) or (n, 3), got {values.shape}")
    ambiguous = values.ndim == 1 and len(values) in _AMBIGUOUS_LENGTHS
    fmt = "ascii" if (ambiguous or not binary) else "binary"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    f = FoamFieldFile(path)
    with f:
        f["FoamFile"] = _header(fmt, cls, path.name, location)
        f.dimensions = dimensions
        # placeholder of a safe length; replaced by hand below for the ambiguous lengths
        f.internal_field = np.zeros(4) if ambiguous else values
        f.boundary_field = boundary
    if ambiguous:
        text = path.read_text()
        body = " ".join(repr(float(v)) for v in values)
        text = re.sub(r"internalField[^;]*;", f"internalField nonuniform List<scalar> {len(values)}({body});",
                      text, count=1)
        path.write_text(text)


def read_field(path: str | Path, n_cells: int, components: int = 1,
               nonnegative: bool = False) -> tuple[np.ndarray, dict[str, Any]]:
    """Read a volume field (ASCII or binary); return (values (n,) or (n,3), boundaryField dict).

    A ``uniform`` internal field is expanded to ``n_cells``. Raises CaseFileError on a missing
    or malformed file, a wrong length, NaN/inf, or (``nonnegative``) negative values.
    """
    path = Path(path)
    if not path.is_file():
        raise CaseFileError(f"{path}: file is missing")
    raw = _read_bytes(path)
    _refuse_directives(path, raw)
    parts = _ascii_parts(raw)
    if parts is not None:
        _check_ascii_entries(path, *parts)
    try:
        f = FoamFieldFile(path)
        raw = f.internal_field
        boundary = f.boundary_field.as_dict() if "boundaryField" in f else {}
    except Exception as exc:
        raise CaseFileError(f"{path}: not a readable OpenFOAM field ({_first_line(exc)})") from None
    try:
        arr = np.asarray(raw, dtype=float)
    except (TypeError, ValueError):
        text = str(raw)
        raise CaseFileError(f"{path}: internalField must hold numbers, got {text[:60]!r}") from None
    want = (n_cells,) if components == 1 else (n_cells, components)
    if arr.ndim == 0 or (components > 1 and arr.shape == (components,)):
        arr = np.broadcast_to(arr, want).copy()
    elif components == 1 and arr.shape == (1,) and n_cells != 1:
        arr = np.full(n_cells, arr[0])
    if arr.shape != want:
        raise CaseFileError(f"{path}: internalField has shape {arr.shape}, the mesh needs {want}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero((~np.isfinite(arr)).reshape(len(arr), -1).any(axis=1))[0])
        raise CaseFileError(f"{path}: internalField holds NaN or inf (first at cell {bad})")
    if nonnegative and np.any(arr < 0):
        bad = int(np.flatnonzero(arr.reshape(len(arr), -1).min(axis=1) < 0)[0])
        raise CaseFileError(f"{path}: internalField must be >= 0, cell {bad} has {arr.reshape(len(arr), -1)[bad].min()}")
    return arr, boundary


def write_list(path: str | Path, data: Any, cls: str, obj: str, binary: bool = True,
               note: str | None = None, location: str | None = None) -> None:
    """Write a headerless-list OpenFOAM file (polyMesh points/faces/owner/neighbour)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    f = FoamFile(path)
    with f:
        f["FoamFile"] = _header("binary" if binary else "ascii", cls, obj, location, note)
        f[None] = data


def read_list(path: str | Path) -> Any:
    """Read a headerless-list OpenFOAM file (ASCII or binary)."""
    path = Path(path)
    if not path.is_file():
        raise CaseFileError(f"{path}: file is missing")
    raw = _read_bytes(path)
    _refuse_directives(path, raw)
    parts = _ascii_parts(raw)
    if parts is not None:
        _check_list_length(path, *parts)
        _check_ascii_entries(path, *parts)
    try:
        data = FoamFile(path)[None]
    except Exception as exc:
        raise CaseFileError(f"{path}: not a readable OpenFOAM list ({_first_line(exc)})") from None
    # foamlib hands back (count, values) when a list's declared length does not match its contents
    if isinstance(data, tuple) and len(data) == 2 and isinstance(data[0], int) and not isinstance(data[1], int):
        raise CaseFileError(f"{path}: the list declares {data[0]} entries but holds {len(data[1])}")
    if data is None or isinstance(data, (int, float, str)):
        raise CaseFileError(f"{path}: holds no list")
    return data


def write_surface_field(path: str | Path, internal: np.ndarray, patches: list[tuple[str, str, np.ndarray]],
                        dimensions: list[int], location: str | None = None) -> None:
    """Write a surfaceScalarField (e.g. the face fluxes phi, m^3/s): internal-face values and, per
    patch in polyMesh order, (name, type, values); 'empty' patches take no values."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.unlink(missing_ok=True)
    internal = np.asarray(internal, dtype=float)
    if len(internal) in _AMBIGUOUS_LENGTHS:
        raise ValueError(f"{path}: {len(internal)} internal faces is too small a mesh")
    boundary: dict[str, dict[str, Any]] = {}
    for name, ptype, values in patches:
        if ptype == "empty":
            boundary[name] = {"type": "empty", "value": np.zeros(0)}
        else:
            vals = np.asarray(values, dtype=float)
            if len(vals) in _AMBIGUOUS_LENGTHS and np.all(vals == vals[0]):
                value: Any = float(vals[0])
            elif len(vals) in _AMBIGUOUS_LENGTHS:
                raise ValueError(f"{path}: patch {name} has {len(vals)} faces; foamlib would write its values "
                                 "as a vector")
            else:
                value = vals
            boundary[name] = {"type": "calculated", "value": value}
    f = FoamFieldFile(path)
    with f:
        f["FoamFile"] = _header("binary", "surfaceScalarField", path.name, location)
        f.dimensions = dimensions
        f.internal_field = internal
        f.boundary_field = boundary


_LIST_START = re.compile(rb"\A\s*(\d+)\s*\(")
_BRACKETS = np.frombuffer(b"({)}", dtype=np.uint8)  # opening ones first


def _ascii_parts(raw: bytes) -> tuple[bytes, bytes] | None:
    """(header, body without // comments) of an ASCII OpenFOAM file; None for a binary one or one
    without a header block. Split once per read, for every check."""
    head_end = raw.find(b"}")
    if head_end < 0 or re.search(rb"format\s+binary", raw[:head_end]):
        return None
    return raw[:head_end], re.sub(rb"//[^\n]*", b"", raw[head_end + 1:])


def _check_list_length(path: Path, head: bytes, body: bytes) -> None:
    """Compare an ASCII list's declared length with a quick count of its entries.

    foamlib's parser falls back to a search that is super-linear in the list length when the two
    disagree (34 s for 1640 labels), so a truncated or hand-edited file is refused here first."""
    if b"FoamFile" not in head:
        return
    m = _LIST_START.match(body)
    if not m:
        return
    end = body.rfind(b")")
    content = body[m.end():end]
    declared = int(m.group(1))
    if re.search(rb"[({]", content):  # entries in brackets (faces) or dictionaries (boundary): count those at depth 0
        a = np.frombuffer(content, dtype=np.uint8)
        at = np.flatnonzero(np.isin(a, _BRACKETS))  # the brackets only: memory ~ entries, not bytes
        opening = np.isin(a[at], _BRACKETS[:2])
        step = np.where(opening, 1, -1).astype(np.int32)
        depth_before = np.cumsum(step, dtype=np.int64) - step
        count = int(np.count_nonzero(opening & (depth_before == 0)))
    else:
        count = len(content.split())
    if count != declared:
        raise CaseFileError(f"{path}: the list declares {declared} entries but holds {count}")


_FIELD_LIST = re.compile(rb"internalField\s+nonuniform\s+List<(\w+)>\s*(\d+)\s*\(")
_WIDTH = {b"scalar": 1, b"vector": 3, b"label": 1}
_LIST_CLASS = re.compile(rb"class\s+(\w+)")
_DIRECTIVE = re.compile(rb"(?m)^\s*(#\w+)|(\$[A-Za-z_{][\w.:/{}]*)")


def _refuse_directives(path: Path, raw: bytes) -> None:
    """FOAM directives (#include, #codeStream, #calc, $var) are not supported: refused, never
    skipped (OpenFOAM would follow them, so the case would mean something else to each tool)."""
    head_end = raw.find(b"}")
    if head_end > 0 and re.search(rb"format\s+binary", raw[:head_end]):
        first = raw.find(b"(", head_end)  # binary data may hold any byte: only the text before it is read
        raw = raw[: first if first > 0 else head_end + 1]
    text = re.sub(rb"//[^\n]*", b"", raw)
    m = _DIRECTIVE.search(text)
    if m:
        word = m.group(1) or m.group(2)
        line = raw[:raw.find(word) + 1].count(b"\n") + 1
        raise CaseFileError(f"{path}: line {line}: '{word.decode(errors='replace')}' (a FOAM directive or "
                            "macro) is not supported by ergosearch; write the values into the file itself")


def _check_ascii_entries(path: Path, head: bytes, body: bytes) -> None:
    """Check an ASCII list's entries with numpy before any parser sees them: numbers only, and
    `(x y z)` groups of the right width for vectors, as many as declared. A bad token makes
    foamlib's parser backtrack for minutes; here it is one message naming the entry."""
    m = _FIELD_LIST.search(body)
    if m is not None:
        kind, n, start, what = m.group(1), int(m.group(2)), m.end(), "internalField entry"
    else:
        m = _LIST_START.match(body)
        cls = _LIST_CLASS.search(head)
        if m is None or cls is None:
            return
        kind = {b"labelList": b"label", b"scalarField": b"scalar", b"vectorField": b"vector"}.get(cls.group(1))
        if kind is None:
            return
        n, start, what = int(m.group(1)), m.end(), "entry"
    width = _WIDTH.get(kind)
    if width is None:
        return
    toks = np.array(body[start:].replace(b"(", b" ( ").replace(b")", b" ) ").split(), dtype="S")
    closes = np.flatnonzero(toks == b")")
    if width == 1:
        end = int(closes[0]) if len(closes) else len(toks)
        if end < n:
            raise CaseFileError(f"{path}: the list declares {n} entries but ends before them")
        if end > n or (toks[:n] == b"(").any():
            raise CaseFileError(f"{path}: the list declares {n} entries but holds more, or an {what} is not a number")
        flat = toks[:n]
    else:
        opens = np.flatnonzero(toks == b"(")
        g = min(n, len(opens), len(closes))
        o, c = opens[:g], closes[:g]
        bad = (c - o - 1 != width) | (o != (np.arange(g) * (width + 2)))
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise CaseFileError(f"{path}: {what} {k} is not a ({' '.join('xyz'[:width])}) group of {width} numbers")
        if g < n or len(closes) <= n or closes[n] != n * (width + 2):
            raise CaseFileError(f"{path}: the list declares {n} entries but "
                                f"{'ends before them' if g < n else 'holds more'}")
        flat = toks[: n * (width + 2)].reshape(n, width + 2)[:, 1:-1].ravel()
    try:
        flat.astype(np.int64 if kind == b"label" else np.float64)
    except (ValueError, OverflowError):
        for j, tok in enumerate(flat):
            try:
                int(tok) if kind == b"label" else float(tok)
            except (ValueError, OverflowError):
                raise CaseFileError(f"{path}: {what} {j // width} holds {tok.decode(errors='replace')!r}, not "
                                    f"{'a label (whole number)' if kind == b'label' else 'a number'}") from None


def read_faces(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A polyMesh faces file as CSR (offsets (F+1,), point indices). ASCII faceLists are read
    with numpy (foamlib's parser needs ~180 MB and a second for the 240k faces of a 60k-cell
    mesh); other layouts (binary, faceCompactList) go through foamlib."""
    path = Path(path)
    if not path.is_file():
        raise CaseFileError(f"{path}: file is missing")
    raw = _read_bytes(path)
    head_end = raw.find(b"}")
    parts = _ascii_parts(raw)
    if parts is not None:
        _check_list_length(path, *parts)
    body = parts[1] if parts is not None else b""
    start = _LIST_START.match(body)
    if head_end > 0 and parts is not None and start:
        inner = body[start.end():body.rfind(b")")]
        try:
            tokens = np.array(inner.replace(b"(", b" ").replace(b")", b" ").split(), dtype=np.int64)
        except ValueError:
            raise CaseFileError(f"{path}: a face holds something other than point labels") from None
        n_faces = int(start.group(1))
        first = int(tokens[0]) if len(tokens) else 0
        if first > 0 and len(tokens) == n_faces * (first + 1) and np.all(tokens[:: first + 1] == first):
            return np.arange(0, first * n_faces + 1, first), tokens.reshape(n_faces, first + 1)[:, 1:].ravel()
        counts = np.zeros(n_faces, dtype=np.int64)  # faces of mixed sizes: walk the counts
        keep = np.ones(len(tokens), dtype=bool)
        pos = 0
        for k in range(n_faces):
            if pos >= len(tokens):
                raise CaseFileError(f"{path}: face {k} is missing")
            counts[k] = tokens[pos]
            keep[pos] = False
            pos += int(tokens[pos]) + 1
        if pos != len(tokens):
            raise CaseFileError(f"{path}: the face sizes do not add up to the labels given")
        return np.concatenate([[0], np.cumsum(counts)]), tokens[keep]
    if re.search(rb"class\s+faceCompactList", raw[:head_end]):
        # OpenFOAM's own compact layout (what its utilities write in binary): offsets, then labels
        try:
            offsets, labels = (np.asarray(x, dtype=np.int64).ravel() for x in FoamFile(path)[None])
        except Exception as exc:
            raise CaseFileError(f"{path}: not a readable faceCompactList ({_first_line(exc)})") from None
        if len(offsets) == 0 or offsets[0] != 0 or offsets[-1] != len(labels) or np.any(np.diff(offsets) < 3):
            raise CaseFileError(f"{path}: a faceCompactList whose offsets do not index its {len(labels)} labels")
        return offsets, labels
    data = read_list(path)
    if isinstance(data, np.ndarray) and data.ndim == 2:
        return np.arange(0, data.size + 1, data.shape[1]), data.astype(np.int64).ravel()
    counts = np.array([len(f) for f in data])
    return np.concatenate([[0], np.cumsum(counts)]), np.concatenate([np.asarray(f, dtype=np.int64) for f in data])
