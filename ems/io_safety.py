"""Safe output: paths checked before any computation, atomic writes, run manifests, JSON.

One place for everything a command writes:

* :func:`check_output_file` and :func:`check_output_dir` run before a
  command computes anything, so a bad ``--out``, ``--csv``, ``--plot``,
  ``-o`` or ``--report`` fails in a second, not after the run;
* :func:`atomic_write_text` / :func:`atomic_path` write through a temporary
  file in the destination folder and rename it into place, so a crash or
  Ctrl-C never leaves half a file where a result was;
* :func:`write_manifest` records a run's inputs, version, time and files, so
  a stale file from an earlier run can never pass for this run's own;
* :func:`json_safe` / :func:`dumps` replace NaN and infinities (not valid
  JSON) by ``null`` with a reason beside them;
* :func:`envelope` / :func:`dumps_envelope` wrap every command's ``--json``
  output in one documented shape (docs/cli.md, "JSON output").
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

from ems.errors import EmsInputError

#: Plot formats matplotlib writes without LaTeX (its ``get_supported_filetypes()`` less
#: ``.pgf``), fixed here so that a path is checked before matplotlib is imported.
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif",
                 ".tiff", ".webp", ".gif")
#: Version of the ``--json`` envelope (docs/cli.md); raised when a top-level key changes
#: meaning or goes away (new keys inside ``results`` do not raise it).
JSON_SCHEMA = "ems-cli/1"
#: Manifest file of a run folder.
MANIFEST = "manifest.json"


def _writable_dir(folder: Path, option: str) -> None:
    if not folder.exists():
        raise EmsInputError(f"folder {folder} does not exist; create it first",
                            parameter=option)
    if not folder.is_dir():
        raise EmsInputError(f"{folder} is not a folder", parameter=option)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise EmsInputError(f"folder {folder} is not writable", parameter=option)
    try:
        # os.access trusts the mode bits; a read-only mount, /proc or root's view of a
        # 0555 folder only show when a file is made. A probe, removed at once.
        fd, probe = tempfile.mkstemp(prefix=".ems-write-check.", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise EmsInputError(f"cannot write in folder {folder} ({exc.strerror or exc})",
                            parameter=option) from None


#: Longest file name most file systems take [bytes].
MAX_NAME_BYTES = 255


def check_output_file(path, option: str, *, suffixes=None, default_suffix=None) -> Path:
    """The path a command will write to, checked before any computation.

    Parameters
    ----------
    path : str or path-like
        The value of the option.
    option : str
        Its name (``--csv``), for the message.
    suffixes : sequence of str, optional
        Allowed suffixes (lower case, with the dot).
    default_suffix : str, optional
        Appended when ``path`` has no suffix (``plotfile`` -> ``plotfile.png``),
        so that the printed path is the path written.

    Returns
    -------
    Path
        The path that will be written.

    Raises
    ------
    EmsInputError
        For an empty path, an existing folder, a missing or unwritable parent
        folder, or a suffix not in ``suffixes``.
    """
    text = str(path)
    if not text.strip():
        raise EmsInputError("empty file name", parameter=option)
    if text == "-":
        raise EmsInputError("'-' (standard output) is not supported; give a file name",
                            parameter=option)
    p = Path(text)
    # Checked first: is_dir() itself fails on a name the file system cannot hold. The
    # temporary file beside it is ".NAME.XXXXXXXX.tmp.SUFFIX", 18 bytes more.
    size = len(p.name.encode()) + (len(default_suffix or "") if not p.suffix else 0)
    if size + 18 > MAX_NAME_BYTES:
        raise EmsInputError(f"file name of {size} bytes is too long (at most "
                            f"{MAX_NAME_BYTES - 18})", parameter=option)
    if p.is_dir():
        raise EmsInputError(f"{p} is a folder; give a file name", parameter=option)
    if default_suffix and not p.suffix:
        p = p.with_name(p.name + default_suffix)
    if suffixes and p.suffix.lower() not in suffixes:
        raise EmsInputError(f"{p}: unsupported format '{p.suffix or '(none)'}'; use one of "
                            f"{', '.join(suffixes)}", parameter=option)
    if p.is_dir():
        raise EmsInputError(f"{p} is a folder; give a file name", parameter=option)
    if p.exists() and not os.access(p, os.W_OK):
        raise EmsInputError(f"{p} exists and is not writable", parameter=option)
    if p.exists() and not p.is_file():
        raise EmsInputError(f"{p} exists and is not a regular file (a device or pipe); give "
                            "a file name", parameter=option)
    _writable_dir(p.parent if str(p.parent) else Path("."), option)
    return p


def check_output_dir(path, option: str) -> Path:
    """An output folder, checked before any computation (created if its parent exists).

    Raises
    ------
    EmsInputError
        When the path is an existing file, its parent folder is missing or
        either is not writable.
    """
    text = str(path)
    if not text.strip():
        raise EmsInputError("empty folder name", parameter=option)
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise EmsInputError(f"{p} exists and is not a folder; give a folder name",
                            parameter=option)
    if p.exists():
        _writable_dir(p, option)
    else:
        _writable_dir(p.parent if str(p.parent) else Path("."), option)
        p.mkdir()
    return p


def announce_overwrite(paths, *, stream=None) -> list[Path]:
    """Say on stderr which existing result files a run will replace; returns them."""
    existing = [Path(p) for p in paths if Path(p).exists()]
    if existing:
        print("note: overwriting " + ", ".join(str(p) for p in existing),
              file=stream or sys.stderr)
    return existing


@contextlib.contextmanager
def atomic_path(path):
    """A temporary path beside ``path``; renamed onto it when the block succeeds.

    On an exception (or Ctrl-C) the temporary file is removed and ``path``
    keeps its previous content.
    """
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix,
                                   dir=path.parent if str(path.parent) else ".")
    except OSError as exc:
        # Name the file the user asked for, not the temporary one.
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    os.close(fd)
    try:
        yield Path(tmp)
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file, then rename)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def _finite_or_reason(value):
    if math.isnan(value):
        return None, "not a number (undefined, e.g. a ratio over zero distance or fuel)"
    return None, f"{'+' if value > 0 else '-'}infinite (a ratio over zero, or no bound)"


def json_safe(value):
    """``value`` with every NaN or infinite float replaced by ``None``.

    In a dict, a replaced field ``x`` gets a companion ``x_null_reason``
    saying why it is null.
    """
    if isinstance(value, dict):
        out = {}
        for k, v in value.items():
            if isinstance(v, float) and not math.isfinite(v):
                out[k], reason = _finite_or_reason(v)
                out[f"{k}_null_reason"] = reason
            else:
                out[k] = json_safe(v)
        return out
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item") and hasattr(value, "dtype"):  # numpy scalar
        return json_safe(value.item())
    return value


def dumps(payload, **kwargs) -> str:
    """``json.dumps`` that never writes NaN or Infinity (see :func:`json_safe`)."""
    kwargs.setdefault("indent", 2)
    return json.dumps(json_safe(payload), allow_nan=False, default=_default, **kwargs)


def envelope(command: str, inputs: dict, results) -> dict:
    """The one ``--json`` shape of every ``ems`` command (docs/cli.md, "JSON output").

    Parameters
    ----------
    command : str
        The sub-command (``"bench"``, ``"cycles show"``, ...).
    inputs : dict
        The arguments as the command used them (defaults resolved).
    results
        What the command computed: a list of rows for the commands that
        print one table, an object otherwise.

    Returns
    -------
    dict
        ``{"ems_version", "schema", "command", "inputs", "results"}``.
    """
    from ems import __version__
    return {"ems_version": __version__, "schema": JSON_SCHEMA, "command": command,
            "inputs": inputs, "results": results}


def cli_inputs(args, **resolved) -> dict:
    """An argparse namespace as the envelope's ``inputs`` (its own keys, values resolved).

    ``func``, ``command``, ``json``, ``debug`` and ``allow_map_paths`` are the
    machinery's, not inputs;
    ``resolved`` replaces defaults the command filled in (the cycle that
    followed the vehicle, the strategy chosen for its kind).
    """
    out = {k.replace("-", "_"): v for k, v in vars(args).items()
           if k not in ("func", "command", "json", "debug", "allow_map_paths")}
    out.update(resolved)
    return out


def dumps_envelope(command: str, inputs: dict, results) -> str:
    """:func:`dumps` of :func:`envelope`."""
    return dumps(envelope(command, inputs, results))


def _default(obj):
    if hasattr(obj, "tolist"):
        return json_safe(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def write_manifest(folder, *, command: str, inputs: dict, files, status: str = "complete",
                   started: float | None = None) -> Path:
    """Write ``folder/manifest.json``: the run's inputs, ems version, times, status and files.

    Files in the folder not listed here are not this run's. Written
    atomically, first with ``status="running"`` and then with the final
    status, so an interrupted run is marked as such.
    """
    from ems import __version__
    folder = Path(folder)
    now = time.time()
    data = {"command": command, "ems_version": __version__, "status": status,
            "started_utc": _utc(started if started is not None else now),
            "written_utc": _utc(now), "inputs": inputs,
            "files": sorted({Path(f).name for f in files})}
    return atomic_write_text(folder / MANIFEST, dumps(data) + "\n")


def _utc(t: float) -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))


def complete_manifest(folder, files, *, command: str) -> Path:
    """Mark the run in ``folder`` complete and add ``files`` to its manifest.

    The inputs come from the manifest the run wrote when it started
    (:class:`ems.runlog.RowLog`); without one, a manifest without inputs is
    written.
    """
    folder = Path(folder)
    try:
        old = json.loads((folder / MANIFEST).read_text())
    except (OSError, ValueError):
        old = {}
    if old.get("command") != command:
        old = {}
    started = old.get("started_utc")
    files = [*old.get("files", []), *files]
    path = write_manifest(folder, command=command, inputs=old.get("inputs", {}), files=files)
    if started:  # keep the start time of the run, not of this call
        data = json.loads(path.read_text())
        data["started_utc"] = started
        atomic_write_text(path, dumps(data) + "\n")
    return path
