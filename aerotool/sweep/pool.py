"""Where the runs go: local worker processes (`LocalPool`, the default) or a Dask cluster
(`DaskPool`, `--scheduler tcp://HOST:PORT`); both `run(tasks, on_row)`, one call per row.

Warm-up runs, time limits, dead workers, Ctrl-C: docs/DEVNOTES.md "Sweeps".
"""

from __future__ import annotations

import importlib
import os
import signal
import time

RUN_TASK = "aerotool.sweep.runner:run_task"
KILL_GRACE_S = 10.0
"""A local worker still busy this long after its task's time limit is killed (the limit itself is
enforced inside the run: aerotool.sweep.runner)."""
MAX_START_FAILURES = 3


def resolve(ref: str):
    mod, _, name = ref.partition(":")
    return getattr(importlib.import_module(mod), name)


def _warm_up() -> None:
    """One short run of the packaged default mission: numba's kernels loaded (or compiled)."""
    from aerotool.sweep.runner import run_task
    from aerotool.mission.model import default_mission_path, load_mission

    m = load_mission(default_mission_path())
    text = m.text + "\n[run]\nmax_duration_s = 12.0\ntime_limit_ends_run = true\n" \
        if "[run]" not in m.text else m.text
    run_task({"run_id": "warm-up", "mission_text": text, "seed": 1, "source": "warm-up"})


def _worker(conn, func_ref: str, warm: bool, parent_pid: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from aerotool.wire.lifeline import preexec_die_with_parent

    preexec_die_with_parent(parent_pid)()          # the worker dies with the sweep
    func = resolve(func_ref)
    if warm:
        _warm_up()
    conn.send(("ready", os.getpid()))
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        conn.send(("row", func(task)))


class _Slot:
    def __init__(self, ctx, func_ref, warm):
        parent, child = ctx.Pipe()
        self.conn = parent
        self.proc = ctx.Process(target=_worker, args=(child, func_ref, warm, os.getpid()),
                                daemon=True, name="aerotool-sweep-worker")
        self.proc.start()
        child.close()
        self.ready = False
        self.task = None
        self.started = 0.0

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5.0)
        self.conn.close()


class LocalPool:
    """`workers` processes on this machine (module doc)."""

    def __init__(self, workers: int | None = None, func: str = RUN_TASK, warm: bool = True,
                 kill_grace_s: float = KILL_GRACE_S):
        self.workers = max(1, workers or os.cpu_count() or 1)
        self.func, self.warm, self.grace = func, warm, kill_grace_s
        self.describe = f"{self.workers} local worker{'s' if self.workers > 1 else ''}"

    @staticmethod
    def _feed(s: _Slot, todo: list) -> bool:
        """Give a ready, idle worker the next task (or tell it to stop); False if it is gone."""
        if s.task is not None or not s.ready:
            return True
        nxt = todo.pop() if todo else None
        try:
            s.conn.send(nxt)
        except OSError:
            if nxt is not None:
                todo.append(nxt)
            return False
        s.task, s.started = nxt, time.monotonic()
        return True

    def run(self, tasks: list[dict], on_row) -> None:
        import multiprocessing as mp
        from multiprocessing.connection import wait

        from aerotool.sweep.runner import error_row

        if not tasks:
            return
        ctx = mp.get_context("spawn")
        todo = list(reversed(tasks))                  # pop() from the end: in order
        n = min(self.workers, len(tasks))
        slots = [_Slot(ctx, self.func, self.warm) for _ in range(n)]
        start_failures = 0
        pending = len(tasks)
        try:
            while pending:
                now = time.monotonic()
                timeout = min([1.0] + [max(0.01, s.started + _limit(s.task) + self.grace - now)
                                       for s in slots if s.task is not None])
                ready = wait([s.conn for s in slots] + [s.proc.sentinel for s in slots],
                             timeout)
                for s in list(slots):
                    dead = False
                    if s.conn in ready:
                        try:
                            kind, payload = s.conn.recv()
                        except (EOFError, OSError):
                            dead = True
                        else:
                            if kind == "ready":
                                s.ready, start_failures = True, 0
                            else:
                                pending -= 1
                                s.task = None
                                on_row(payload)
                            if self._feed(s, todo):
                                continue
                            dead = True
                    elif s.proc.sentinel in ready:
                        dead = True
                    expired = (s.task is not None and
                               time.monotonic() > s.started + _limit(s.task) + self.grace)
                    if not (dead or expired):
                        continue
                    s.kill()
                    slots.remove(s)
                    if s.task is not None:
                        why = (f"worker died ({_exit_text(s.proc)})" if dead else
                               f"time limit of {_limit(s.task):g} s (wall clock) reached; "
                               f"worker killed")
                        pending -= 1
                        on_row(error_row(s.task, why, time.monotonic() - s.started))
                    elif not s.ready:
                        start_failures += 1
                        if start_failures > MAX_START_FAILURES:
                            raise RuntimeError(f"sweep workers fail to start "
                                               f"({_exit_text(s.proc)})")
                    if todo:
                        slots.append(_Slot(ctx, self.func, self.warm))
                if pending and not slots:
                    raise RuntimeError("no sweep worker left with tasks to do")   # a bug
        finally:
            for s in slots:
                try:
                    if s.proc.is_alive() and s.task is None and s.ready:
                        s.conn.send(None)
                except OSError:
                    pass
            for s in slots:
                s.proc.join(0.5 if s.task is None else 0.0)
                s.kill()


def _limit(task: dict) -> float:
    """A task's wall-clock limit, s."""
    return float(task.get("time_limit_s") or 1e9)


def _exit_text(proc) -> str:
    code = proc.exitcode
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class DaskPool:
    """The tasks on a Dask distributed cluster (module doc)."""

    def __init__(self, address: str, func: str = RUN_TASK, connect_timeout_s: float = 30.0):
        self.address, self.func, self.connect_timeout_s = address, func, connect_timeout_s
        self.describe = f"Dask scheduler {address}"

    def run(self, tasks: list[dict], on_row) -> None:
        from aerotool.errors import UsageError
        from aerotool.sweep.runner import error_row

        try:
            from distributed import Client, as_completed
        except ImportError:
            raise UsageError("--scheduler needs Dask: pip install 'aerotool[cluster]'") from None
        if not tasks:
            return
        try:
            client = Client(self.address, timeout=self.connect_timeout_s,
                            set_as_default=False)
        except (OSError, TimeoutError) as e:
            raise UsageError(f"--scheduler {self.address}: cannot connect: {e}") from None
        try:
            if self.func == RUN_TASK:
                client.run(_warm_up)             # every worker loads numba's kernels first
            func = resolve(self.func)
            by_key = {}
            futures = []
            for t in tasks:
                f = client.submit(func, t, key=f"aerotool-sweep-{t['run_id']}", pure=False)
                by_key[f.key] = t
                futures.append(f)
            try:
                for f in as_completed(futures, loop=client.loop):
                    t = by_key[f.key]
                    try:
                        row = f.result()
                    except Exception as e:  # noqa: BLE001 - KilledWorker and the like
                        row = error_row(t, f"{type(e).__name__}: {e}")
                    f.release()
                    on_row(row)
            finally:
                client.cancel([f for f in futures if not f.done()])
        finally:
            client.close()
