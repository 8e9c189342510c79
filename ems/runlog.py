"""Finished work on disk as it completes: the row log of ``ems bench`` and ``ems sweep``.

A run appends one JSON line per finished unit of work (a benchmark's
(vehicle, cycle) pair, a sweep's batch) to ``OUT/rows.jsonl`` and flushes it
to disk, so Ctrl-C or a crash keeps everything finished. The first line
holds the run's inputs; ``--resume`` accepts a log only when they are the
same, and skips the units it already holds. The folder's manifest
(:func:`ems.io_safety.write_manifest`) says whether the run completed.
"""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

from ems import io_safety
from ems.errors import EmsInputError

ROW_LOG = "rows.jsonl"


class RowLog:
    """Append-only log of finished units in ``folder/rows.jsonl``.

    Parameters
    ----------
    folder : Path
        Output folder (already checked writable).
    command : str
        ``bench`` or ``sweep``.
    inputs : dict
        Everything that determines the rows (JSON-serialisable).
    resume : bool
        Keep the units of an existing log with the same inputs; otherwise an
        existing log is replaced (announced on stderr).
    """

    def __init__(self, folder, command: str, inputs: dict, *, resume: bool = False):
        self.folder = Path(folder)
        self.path = self.folder / ROW_LOG
        self.command = command
        self.inputs = json.loads(io_safety.dumps(inputs))
        self.done: dict[str, list] = {}
        if resume:
            self._load()
        elif self.path.exists():
            io_safety.announce_overwrite([self.path])
        if not resume or not self.path.exists():
            io_safety.atomic_write_text(self.path, json.dumps(
                {"command": command, "inputs": self.inputs}) + "\n")
        io_safety.write_manifest(self.folder, command=command, inputs=self.inputs,
                                 files=[self.path], status="running")
        self._fh = self.path.open("a")

    def _load(self):
        if not self.path.exists():
            raise EmsInputError(f"nothing to resume: {self.path} does not exist",
                                parameter="--resume")
        lines = self.path.read_text().splitlines()
        try:
            head = json.loads(lines[0]) if lines else {}
        except json.JSONDecodeError:
            head = {}
        if head.get("command") != self.command or head.get("inputs") != self.inputs:
            raise EmsInputError(
                f"cannot resume from {self.path}: it was written by a run with other inputs "
                f"({json.dumps(head.get('inputs'))[:200]}); rerun with the same options, or "
                "without --resume to start over", parameter="--resume")
        good = 1
        for line in lines[1:]:
            try:
                entry = json.loads(line)
                self.done[entry["key"]] = entry["rows"]
                good += 1
            except (json.JSONDecodeError, KeyError, TypeError):
                break  # a line cut short by the interruption: its unit runs again
        if good < len(lines):
            io_safety.atomic_write_text(self.path, "\n".join(lines[:good]) + "\n")

    def add(self, key: str, rows: list) -> None:
        """Record a finished unit and flush it to disk."""
        self.done[key] = rows
        self._fh.write(json.dumps({"key": key, "rows": json.loads(io_safety.dumps(rows))})
                       + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self, status: str, files=(), started=None) -> None:
        """Close the log and write the manifest with the run's final status and files."""
        if not self._fh.closed:
            self._fh.close()
        io_safety.write_manifest(self.folder, command=self.command, inputs=self.inputs,
                                 files=[self.path, *files], status=status, started=started)

    def interrupted(self, total: int, unit: str) -> None:
        """Mark the run interrupted and say on stderr where its finished work is."""
        self.close("interrupted")
        print(f"\nkept the {len(self.done)} finished of {total} {unit} in {self.path}; rerun the "
              "same command with --resume to finish", file=sys.stderr)


def worker_init(jobs: int) -> None:
    """Pool initializer: workers ignore Ctrl-C (the parent handles it), share the cores."""
    from ems.workers import share_cores
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    share_cores(jobs)


def stop_pool(pool) -> None:
    """Stop a ProcessPoolExecutor now: cancel queued work and end running workers."""
    # The executor has no public way to end running tasks; its worker processes
    # do. Take them before shutdown(), which drops the executor's reference.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        proc.terminate()


def run_in_pool(function, args, todo, jobs, finish) -> None:
    """Run ``function(*args[i])`` for each ``i`` of ``todo`` on ``jobs`` worker processes.

    Each result goes to ``finish(i, result)`` as it completes; on Ctrl-C or a
    crash the pool is stopped at once (its workers ignore Ctrl-C) and the
    exception propagates, so the caller can say where the finished work is.
    """
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from ems.workers import pool_context
    pool = ProcessPoolExecutor(max_workers=jobs, initializer=worker_init, initargs=(jobs,),
                               mp_context=pool_context())
    try:
        futures = {pool.submit(function, *args[i]): i for i in todo}
        for future in as_completed(futures):
            finish(futures[future], future.result())
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown()
