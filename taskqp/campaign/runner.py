"""The Dask runner: one task per episode, results appended to a JSON-lines file as episodes finish.

By default the episodes run on an embedded ``distributed.LocalCluster`` (one single-threaded worker process
per requested worker); with ``scheduler`` they run on an existing Dask cluster. A task receives only the
config, the seed and the episode index (names and numbers): the worker loads the robot once and keeps it,
with its compiled kernels, for the following episodes. Each finished row is written as one line and flushed,
so an interrupted run keeps every episode it finished; ``resume`` reads such a file and runs only the
missing episodes (the rows carry the campaign's fingerprint, checked on resume).

Dask is imported only here, when a campaign runs: without the ``campaign`` extra the error names it.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, TextIO

from ..exceptions import TaskqpError
from .config import CampaignConfig
from .episode import run_episode

#: Seconds allowed to reach an existing scheduler.
CONNECT_TIMEOUT = 3.0


class CampaignDependencyError(TaskqpError, ImportError):
    """The campaign's Dask dependency is missing; the message names the extra to install."""


class SchedulerError(TaskqpError, ConnectionError):
    """The Dask scheduler given by address cannot be reached."""


class ResultsFileError(TaskqpError):
    """A results file to resume belongs to another campaign or cannot be read."""


def episode_task(config: dict[str, Any], seed: int, index: int) -> dict[str, Any]:
    """What a Dask worker runs: one episode, from plain data (the worker keeps its robots between tasks)."""
    campaign = CampaignConfig.from_dict(config)
    try:
        row, _ = run_episode(campaign, seed, index)
    except Exception as exc:  # a draw that fails is an episode result too, not the end of the campaign
        row = {"index": int(index), "seed": int(seed), "fingerprint": campaign.fingerprint(seed),
               "exception": {"type": type(exc).__name__, "message": str(exc)[:500], "where": ["drawing"]}}
    return row


def read_results(path: Path, fingerprint: str | None = None) -> list[dict[str, Any]]:
    """The complete rows of a results file (a last line cut by an interruption is dropped); with
    ``fingerprint``, every row must belong to that campaign (ResultsFileError otherwise)."""
    rows = []
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise ResultsFileError(f"cannot read results file {path}: {exc}") from None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):
                break  # the line being written when the run was stopped
            raise ResultsFileError(f"{path}:{number}: not a JSON line; a results file holds one episode per "
                                   "line") from None
        if fingerprint is not None and row.get("fingerprint") != fingerprint:
            raise ResultsFileError(f"{path}:{number}: episode from another campaign (fingerprint "
                                   f"{row.get('fingerprint')!r}, this campaign {fingerprint!r}); resume with the "
                                   "same --seed and options, or write to a new file")
        rows.append(row)
    return rows


class Progress:
    """A tqdm bar on a terminal, else a plain line (count, percent, elapsed, ETA) every ``every`` s."""

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None, every: float = 5.0,
                 enabled: bool = True) -> None:
        self.total, self.done, self.every = total, done, every
        self.stream = stream or sys.stdout
        self.start = time.perf_counter()
        self.last = -math.inf
        self.initial = done
        self.bar = None
        self.enabled = enabled
        if enabled and self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=done, unit="episode", desc="campaign", file=self.stream)

    def update(self, count: int = 1) -> None:
        self.done += count
        if self.bar is not None:
            self.bar.update(count)
            return
        now = time.perf_counter()
        if self.enabled and (now - self.last >= self.every or self.done == self.total):
            self.last = now
            elapsed = now - self.start
            rate = (self.done - self.initial) / elapsed if elapsed > 0 else 0.0
            eta = (self.total - self.done) / rate if rate > 0 else math.inf
            eta_text = f"{eta:.0f} s" if math.isfinite(eta) else "?"
            print(f"campaign: {self.done}/{self.total} episodes ({100.0 * self.done / max(self.total, 1):.0f} %), "
                  f"{elapsed:.0f} s elapsed, ETA {eta_text}", file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise CampaignDependencyError("taskqp campaign runs its episodes on Dask, which is not installed; install "
                                      "the campaign extra: pip install 'taskqp[campaign]'") from None
    return distributed


def _client(workers: int, scheduler: str | None) -> tuple[Any, Any]:
    """(client, local cluster or None)."""
    distributed = _distributed()
    if scheduler is not None:
        try:
            return distributed.Client(scheduler, timeout=CONNECT_TIMEOUT), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler!r} within {CONNECT_TIMEOUT:g} s "
                                 f"({type(exc).__name__}: {exc}); start one with `dask scheduler` and workers "
                                 "with `dask worker ADDRESS`, or leave out --scheduler to run on this machine"
                                 ) from None
    import logging
    import warnings

    with warnings.catch_warnings():  # the scheduler's health endpoint moves to a free port when 8787 is taken
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                           dashboard_address=None, silence_logs=logging.ERROR)
    return distributed.Client(cluster), cluster


def run_campaign(config: CampaignConfig, seed: int, episodes: int, workers: int | None = None,
                 scheduler: str | None = None, results: Path | None = None, resume: bool = False,
                 progress: bool = True, progress_stream: TextIO | None = None,
                 on_row: Callable[[dict[str, Any]], None] | None = None,
                 indices: Iterable[int] | None = None) -> list[dict[str, Any]]:
    """Run episodes ``0 .. episodes-1`` of the campaign ``(config, seed)`` and return every row by index.

    ``results`` is the JSON-lines file the rows are appended to as they finish (flushed line by line);
    ``resume`` keeps the rows already in it and runs only the others. ``workers`` (default: the machine's
    cores) sizes the embedded cluster; ``scheduler`` ("tcp://host:8786") uses an existing one instead.
    """
    fingerprint = config.fingerprint(seed)
    done: dict[int, dict[str, Any]] = {}
    if resume and results is not None and results.exists():
        for row in read_results(results, fingerprint):
            done[int(row["index"])] = row
    wanted = list(range(episodes)) if indices is None else list(indices)
    todo = [i for i in wanted if i not in done]
    bar = Progress(len(wanted), len(wanted) - len(todo), stream=progress_stream, enabled=progress)
    out = None
    if results is not None:
        results.parent.mkdir(parents=True, exist_ok=True)
        out = results.open("a")
    client = cluster = None
    try:
        if todo:
            client, cluster = _client(workers or os.cpu_count() or 1, scheduler)
            data = config.to_dict()
            futures = client.map(episode_task, [data] * len(todo), [seed] * len(todo), todo, pure=False)
            for future in _distributed().as_completed(futures):
                row = future.result()
                done[int(row["index"])] = row
                if out is not None:
                    out.write(json.dumps(row) + "\n")
                    out.flush()
                if on_row is not None:
                    on_row(row)
                bar.update()
    finally:
        bar.close()
        if out is not None:
            out.close()
        _shut_down(client, cluster)
    return [done[i] for i in wanted if i in done]


#: Seconds the client and the embedded cluster get to close (worker processes are killed after that).
CLOSE_TIMEOUT = 30


def _shut_down(client: Any, cluster: Any) -> None:
    """Close the client and the embedded cluster. Every row is already written: a worker that is slow to stop on
    a loaded machine (Dask's close timing out) must not turn a finished campaign into a traceback."""
    for part in (client, cluster):
        if part is None:
            continue
        try:
            part.close(timeout=CLOSE_TIMEOUT)
        except (TimeoutError, asyncio.TimeoutError, OSError) as exc:  # the same class from Python 3.11 on
            print(f"campaign: closing the Dask {type(part).__name__} timed out ({exc!r}); its workers are left to "
                  "exit on their own, every episode was written", file=sys.stderr)
