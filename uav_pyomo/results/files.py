"""Result folders written atomically: CSV tables, a JSON summary, PNG figures, text.

A results folder is assembled in a temporary sibling folder (``.<name>.partial-<pid>-XXXX`` next
to the target) and renamed into place only when every file has been written, so a reader never
sees a half-written folder and an error leaves nothing behind; a staging folder that a killed
run left is removed by the next write into the same parent. Every folder gets a manifest
(:data:`MANIFEST_NAME`) listing the files written. An existing folder is never replaced unless
``overwrite=True``, and then only when it is empty or holds nothing but what its manifest lists
(a user's own files are never deleted); it is swapped out by renames and deleted only after the
new folder is in place (on an error the old folder is put back). :class:`ResultsLock` keeps two
runs from writing the same folder.

Content is a mapping of relative file names to objects; the extension says the format:

========== =========================== ===================================================
extension  object                      written as
========== =========================== ===================================================
``.csv``   ``pandas.DataFrame``        CSV, no index column (a non-default index becomes
                                       columns); units belong in the column names
``.json``  mapping                     canonical-ish JSON (sorted keys, indent 2; NaN and
                                       infinities as ``null``; numpy scalars as numbers)
``.png``   ``matplotlib.figure.Figure`` PNG
``.md``,   ``str``                     text (UTF-8)
``.txt``
========== =========================== ===================================================

Names may contain ``/`` for subfolders (``"dtp/design.csv"``). A :class:`DrawnWhenWritten`
value stands for content that is only made while the folder is written (figures: the command
line prints its summary first); its key names the group, its files go in the key's folder.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import math
import os
import platform
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path, PurePosixPath

import numpy as np
import pandas as pd

PACKAGE_DISTRIBUTIONS = {
    "pyomo": "pyomo",
    "casadi": "casadi",
    "cyipopt": "cyipopt-wheels",
    "numpy": "numpy",
    "scipy": "scipy",
    "pandas": "pandas",
    "matplotlib": "matplotlib",
    "uav_pyomo": "uav_pyomo",
}


def to_jsonable(obj):
    """Plain JSON types: numpy scalars and arrays to numbers and lists, tuples to lists,
    non-finite floats to ``None``, paths to strings; mapping keys to strings."""
    if isinstance(obj, Mapping):
        return {str(key): to_jsonable(value) for key, value in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [to_jsonable(value) for value in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} {obj!r} to JSON")


def canonical_json(obj) -> str:
    """Compact JSON with sorted keys: equal configurations give equal text."""
    return json.dumps(
        to_jsonable(obj), sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    )


def config_hash(configuration: Mapping) -> str:
    """sha256 (hex) of the canonical JSON of a configuration dict (e.g. ``UavConfig.to_dict()``)."""
    return hashlib.sha256(canonical_json(configuration).encode("ascii")).hexdigest()


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on (``"not installed"``
    if absent)."""
    versions = {"python": platform.python_version()}
    for name, distribution in PACKAGE_DISTRIBUTIONS.items():
        try:
            versions[name] = importlib.metadata.version(distribution)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


#: File that marks a folder as written by this tool and lists what it wrote (the only files
#: ``overwrite`` may delete).
MANIFEST_NAME = "uav_pyomo_manifest.json"
#: The manifest's ``generator`` value.
GENERATOR = "uav-pyomo"
#: Version of the manifest's layout.
MANIFEST_FORMAT = 1
_STAGING_KINDS = ("partial", "old")


class ResultsFolderError(OSError):
    """The results folder cannot be written or replaced; the message says why and what to do."""


class ResultsFolderExists(ResultsFolderError, FileExistsError):
    """The results folder exists and may not be replaced."""


class ResultsFolderLocked(ResultsFolderError):
    """Another process is writing the same results folder."""


def _manifest(path: Path) -> dict | None:
    """The folder's manifest, or ``None`` when it has none that this tool wrote."""
    try:
        data = json.loads((path / MANIFEST_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("generator") != GENERATOR:
        return None
    files = data.get("files")
    return data if isinstance(files, list) and all(isinstance(f, str) for f in files) else None


def foreign_entries(path: str | Path) -> list[str]:
    """Entries of folder ``path`` (relative, recursive) that this tool did not write there.

    Empty for an empty folder and for a results folder holding only the files its manifest
    lists (and the folders they are in); everything else is someone else's.
    """
    path = Path(path)
    manifest = _manifest(path)
    written = set(manifest["files"]) if manifest else set()
    folders = {str(PurePosixPath(f).parents[i]) for f in written
               for i in range(len(PurePosixPath(f).parents) - 1)}
    allowed = written | folders | ({MANIFEST_NAME} if manifest else set())
    entries = []
    for root, dirs, names in os.walk(path):
        for name in dirs + names:
            relative = Path(root, name).relative_to(path).as_posix()
            if relative not in allowed:
                entries.append(relative)
    return sorted(entries)


def _protected_reason(target: Path) -> str | None:
    cwd = Path.cwd().absolute()
    if target == cwd or target in cwd.parents:
        return "it is (or contains) the current directory"
    if target == Path.home().absolute() or target in Path.home().absolute().parents:
        return "it is (or contains) the home directory"
    if target.parent == target:
        return "it is the root of the file system"
    return None


def _nearest_existing(path: Path) -> Path:
    probe = path
    while not (probe.exists() or probe.is_symlink()):
        probe = probe.parent
    return probe


def _check_creatable(target: Path) -> None:
    """Raise unless the parent folders of ``target`` exist or can be made, and are writable.

    The writability is probed by making (and removing) a folder in the nearest existing one,
    since permission bits say nothing for the root user or a read-only file system.
    """
    existing = _nearest_existing(target.parent)
    if not existing.is_dir():
        raise ResultsFolderError(f"results folder {target} cannot be created: {existing} is a "
                                 "file, not a folder")
    try:
        Path(tempfile.mkdtemp(prefix=".uav_pyomo-write-test-", dir=existing)).rmdir()
    except OSError as err:
        raise ResultsFolderError(f"results folder {target} cannot be created: {existing} is not "
                                 f"writable ({err.strerror or err})") from None


def check_target(directory: str | Path, overwrite: bool = False) -> Path:
    """The absolute target folder, after checking that it may be written (nothing is changed).

    The folder may be written when it does not exist and its parents can be made and written,
    or, with ``overwrite``, when it is empty or holds only what this tool wrote there (its
    :data:`MANIFEST_NAME` lists every file). The current directory, the home directory and
    their ancestors are never replaced.

    Raises
    ------
    ResultsFolderExists
        If ``directory`` exists and may not be replaced (the message says why).
    ResultsFolderError
        If it cannot be created (a parent is a file, or not writable).
    """
    target = Path(directory).absolute()
    if target.exists() or target.is_symlink():
        if not target.is_dir() or target.is_symlink():
            raise ResultsFolderExists(f"results path {target} exists and is not a folder")
        if not overwrite:
            raise ResultsFolderExists(
                f"results folder {target} already exists; choose another folder or allow "
                "overwriting it (overwrite=True, command line --overwrite)")
        reason = _protected_reason(target)
        foreign = foreign_entries(target)
        if reason is None and foreign:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5
                                              else "")
            reason = f"it holds files this tool did not write ({shown})"
        if reason is not None:
            raise ResultsFolderExists(
                f"results folder {target} will not be overwritten: {reason}; --overwrite only "
                "replaces an empty folder or a results folder of uav-pyomo holding nothing "
                "else; choose another folder")
    _check_creatable(target)
    return target


def _staging_prefix(target: Path, kind: str) -> str:
    return f".{target.name}.{kind}-{os.getpid()}-"


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's live process
        return True
    return True


def remove_stale_staging(parent: str | Path) -> list[Path]:
    """Remove the staging folders (``.<name>.partial-<pid>-*``, ``.<name>.old-<pid>-*``) that
    runs killed while writing left in ``parent``; those of live processes are kept. Returns
    the folders removed."""
    parent = Path(parent)
    removed = []
    if not parent.is_dir():
        return removed
    for entry in parent.iterdir():
        name = entry.name
        if not (name.startswith(".") and entry.is_dir()):
            continue
        for kind in _STAGING_KINDS:
            marker = f".{kind}-"
            head, sep, tail = name.rpartition(marker)
            pid_text = tail.split("-", 1)[0]
            if sep and head and pid_text.isdigit() and not _process_alive(int(pid_text)):
                shutil.rmtree(entry, ignore_errors=True)
                removed.append(entry)
                break
    return removed


class ResultsLock:
    """An exclusive lock on a results folder for the life of a run (``.<name>.lock`` beside it).

    The lock is an advisory ``flock`` on the file, so it is released by the operating system
    when its process ends, however it ends; :meth:`release` also removes the file, and the
    parent folders the lock had to create if nothing was written in them.

    Raises
    ------
    ResultsFolderLocked
        If another process holds the lock of the same folder.
    """

    def __init__(self, directory: str | Path) -> None:
        import fcntl

        self.target = Path(directory).absolute()
        parent = self.target.parent
        missing = []
        probe = parent
        while not probe.exists():
            missing.append(probe)
            probe = probe.parent
        parent.mkdir(parents=True, exist_ok=True)
        self._created = missing
        self.path = parent / f".{self.target.name}.lock"
        self._file = open(self.path, "a+", encoding="utf-8")
        try:
            fcntl.flock(self._file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._file.close()
            self._remove_created()
            raise ResultsFolderLocked(
                f"results folder {self.target} is being written by another run (lock "
                f"{self.path}); wait for it to end or choose another folder") from None
        self._file.seek(0)
        self._file.truncate()
        self._file.write(f"{os.getpid()}\n")
        self._file.flush()
        remove_stale_staging(parent)

    def _remove_created(self) -> None:
        for folder in self._created:  # innermost first
            try:
                folder.rmdir()
            except OSError:
                break

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        if self._file.closed:
            return
        try:
            self.path.unlink()
        except FileNotFoundError:
            pass
        self._file.close()
        self._remove_created()

    def __enter__(self) -> "ResultsLock":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


class DrawnWhenWritten:
    """Content made only when its results folder is written (:func:`write_results`).

    Parameters
    ----------
    draw : callable
        ``draw() -> {file name: object}``, names relative to the folder of this entry's key
        (key ``"figures"``: the results folder; ``"dtp/figures"``: its ``dtp/`` subfolder).
        Called once, before anything is written: an error or a signal in it leaves no folder
        (and an existing one untouched), as one while writing does.
    """

    def __init__(self, draw) -> None:
        self.draw = draw


def _drawn(content: Mapping[str, object]) -> dict[str, object]:
    """``content`` with every :class:`DrawnWhenWritten` entry replaced by what it draws."""
    items = {}
    for name, item in content.items():
        if isinstance(item, DrawnWhenWritten):
            folder = PurePosixPath(name).parent
            items.update({str(folder / drawn) if str(folder) != "." else drawn: value
                          for drawn, value in item.draw().items()})
        else:
            items[name] = item
    return items


def _relative_path(name: str) -> PurePosixPath:
    path = PurePosixPath(name)
    if path.is_absolute() or not path.parts or ".." in path.parts:
        raise ValueError(f"result file name {name!r} must be a relative path inside the folder")
    if str(path) == MANIFEST_NAME:
        raise ValueError(f"result file name {name!r} is reserved for the folder's manifest")
    return path


def _write_item(path: Path, item) -> None:
    suffix = path.suffix.lower()
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".csv":
        if not isinstance(item, pd.DataFrame):
            raise TypeError(f"{path.name}: a .csv file needs a pandas DataFrame, "
                            f"got {type(item).__name__}")
        default_index = isinstance(item.index, pd.RangeIndex) and item.index.name is None
        (item if default_index else item.reset_index()).to_csv(path, index=False)
    elif suffix == ".json":
        if not isinstance(item, Mapping):
            raise TypeError(f"{path.name}: a .json file needs a mapping, got {type(item).__name__}")
        text = json.dumps(to_jsonable(item), sort_keys=True, indent=2, allow_nan=False)
        path.write_text(text + "\n", encoding="utf-8")
    elif suffix == ".png":
        from matplotlib.figure import Figure

        if not isinstance(item, Figure):
            raise TypeError(f"{path.name}: a .png file needs a matplotlib Figure, "
                            f"got {type(item).__name__}")
        item.savefig(path, dpi=120)
    elif suffix in (".md", ".txt"):
        if not isinstance(item, str):
            raise TypeError(f"{path.name}: a {suffix} file needs a str, got {type(item).__name__}")
        path.write_text(item, encoding="utf-8")
    else:
        raise ValueError(f"{path.name}: unsupported extension {suffix!r}; "
                         "use .csv, .json, .png, .md or .txt")


def write_results(
    directory: str | Path, content: Mapping[str, object], overwrite: bool = False
) -> Path:
    """Write ``content`` (file name -> object, see the module docstring) as folder ``directory``.

    Parameters
    ----------
    directory
        The results folder; its parent folders are created if needed.
    content
        Relative file names (extension gives the format) to DataFrames, mappings, Figures, text,
        or :class:`DrawnWhenWritten` groups (drawn here, before anything is written).
    overwrite
        Replace an existing folder if it is empty or holds only what this tool wrote there
        (:func:`check_target`). Without it an existing folder raises ``FileExistsError``
        before anything is written.

    The folder gets a :data:`MANIFEST_NAME` listing the files written. Staging folders that
    runs killed while writing left beside the target are removed (:func:`remove_stale_staging`).

    Returns
    -------
    pathlib.Path
        The absolute path of the folder written.
    """
    target = check_target(directory, overwrite)
    for name, item in content.items():
        if not isinstance(item, DrawnWhenWritten):
            _relative_path(name)  # bad names are refused before anything is drawn
    items = [(_relative_path(name), item) for name, item in _drawn(content).items()]
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_staging(target.parent)
    staging = Path(tempfile.mkdtemp(prefix=_staging_prefix(target, "partial"), dir=target.parent))
    try:
        for relative, item in items:
            _write_item(staging.joinpath(*relative.parts), item)
        _write_item(staging / MANIFEST_NAME, {
            "generator": GENERATOR, "format_version": MANIFEST_FORMAT,
            "files": sorted(str(relative) for relative, _ in items)})
        umask = os.umask(0)
        os.umask(umask)
        staging.chmod(0o777 & ~umask)  # mkdtemp makes it private; give it normal permissions
        if target.exists():
            check_target(target, overwrite)
            retired = Path(tempfile.mkdtemp(prefix=_staging_prefix(target, "old"),
                                            dir=target.parent))
            os.replace(target, retired)  # retired is an empty folder: replaced by the old results
            try:
                os.replace(staging, target)
            except BaseException:
                os.replace(retired, target)
                raise
            shutil.rmtree(retired, ignore_errors=True)
        else:
            os.rename(staging, target)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return target


#: Version of the layout of ``summary.json`` (its ``format_version``; the manifest has its own,
#: :data:`MANIFEST_FORMAT`), raised when a key is renamed, moved or removed. 2: ``generator``,
#: ``format_version`` and resolved ``run_options`` written by :func:`run_summary`; the stage
#: times each once (no ``solver_total``).
SUMMARY_FORMAT_VERSION = 2


def run_summary(
    model,
    results,
    *,
    configuration: Mapping | None = None,
    timings: Mapping[str, float] | None = None,
    kkt=None,
    run_options: Mapping | None = None,
    details: Mapping | None = None,
) -> dict:
    """The JSON summary of a run: status, objective with units, stage times, options as used,
    versions, configuration hash.

    The status holds IPOPT's termination and message, ``acceptable`` (IPOPT stopped at its
    acceptable level), ``final_residuals`` (IPOPT's unscaled primal, dual and complementarity
    residuals at its last iterate) and ``description``
    (:func:`uav_pyomo.solver.termination_text`: "optimal", "solved to acceptable level" with
    the residuals, or IPOPT's message).

    Parameters
    ----------
    model : pyomo Block
        The solved model (its active objective is evaluated at the current values).
    results : CyipoptCasadiResults
        Results of :func:`uav_pyomo.solver.solve`.
    configuration : mapping, optional
        The configuration as a plain dict; its sha256 is stored as ``configuration_hash``.
    timings : mapping, optional
        Wall time in seconds of each stage the caller ran around the solve, each once and none
        inside another (e.g. ``build``, ``initialization_<stage>``, ``certificate``,
        ``reporting``), and optionally ``total``, the whole run. The solve's own stages are added
        as ``solver_ipopt``, ``solver_setup_and_loading`` (the rest of the solve: checks before
        IPOPT, loading the solution and multipliers) and, when the solve converted the model
        itself rather than reusing a converted NLP, ``solver_conversion`` and
        ``solver_derivatives``.
    kkt : KKTReport, optional
        Certificate of the point; its residuals and ``passed()`` are stored under ``kkt``.
    run_options : mapping, optional
        The options the run used, resolved (the values, never None for "the default"), stored
        under ``run_options``: they are not part of the configuration (nor of its hash).
    details : mapping, optional
        Problem-specific entries, stored under ``details``.

    Returns
    -------
    dict
        With ``format_version`` (:data:`SUMMARY_FORMAT_VERSION`) and ``generator``
        (:data:`GENERATOR`) at the top level.

    Raises
    ------
    ValueError
        If a run option is None, or a timing names one of the solver's own stages.
    """
    import pyomo.environ as pyo

    from uav_pyomo.results.tables import units_text
    from uav_pyomo.solver import termination_text

    objectives = list(model.component_data_objects(pyo.Objective, active=True, descend_into=True))
    objective = None
    if objectives:
        obj = objectives[0]
        objective = {
            "name": obj.name,
            "sense": "minimize" if obj.sense == pyo.minimize else "maximize",
            "value": pyo.value(obj, exception=False),
            "units": units_text(obj.expr),
        }
    solver = results.solver
    status = {
        "optimal": bool(pyo.check_optimal_termination(results)),
        "termination_condition": str(solver.termination_condition),
        "solver_status": str(solver.status),
        "message": str(solver.message),
        "ipopt_status": getattr(results, "ipopt_status", None),
        "iterations": int(solver.iterations) if solver.iterations is not None else None,
        "solution_loaded": bool(getattr(results, "solution_loaded", False)),
        "acceptable": bool(getattr(results, "acceptable", False)),
        "final_residuals": dict(getattr(results, "final_residuals", {})),
        "description": termination_text(results),
    }
    solver_times = getattr(results, "timing", {})
    solver_stages = {"solver_ipopt": solver_times.get("ipopt", 0.0)}
    for stage in ("conversion", "derivatives"):
        if solver_times.get(stage, 0.0) > 0.0:  # 0: the solve reused an NLP converted earlier
            solver_stages[f"solver_{stage}"] = solver_times[stage]
    if "total" in solver_times:
        solver_stages["solver_setup_and_loading"] = max(
            0.0, solver_times["total"] - sum(solver_times.get(stage, 0.0)
                                             for stage in ("conversion", "derivatives", "ipopt")))
    stage_times = dict(timings or {})
    clash = sorted(key for key in stage_times if key.startswith("solver_"))
    if clash:
        raise ValueError(f"timings {clash}: the solver's own stages are taken from the results")
    stage_times.update(solver_stages)
    options = dict(run_options or {})
    unresolved = sorted(key for key, value in options.items() if value is None)
    if unresolved:
        raise ValueError(f"run_options {unresolved} are None: give the values the run used")
    summary = {
        "format_version": SUMMARY_FORMAT_VERSION,
        "generator": GENERATOR,
        "status": status,
        "objective": objective,
        "problem_size": {
            "variables": results.problem.number_of_variables,
            "constraints": results.problem.number_of_constraints,
        },
        "timings_s": stage_times,
        "package_versions": package_versions(),
        "configuration_hash": None if configuration is None else config_hash(configuration),
    }
    if options:
        summary["run_options"] = options
    if kkt is not None:
        summary["kkt"] = {"passed": bool(kkt.passed()), **kkt.to_frame()["value"].to_dict()}
    if details:
        summary["details"] = dict(details)
    return summary
