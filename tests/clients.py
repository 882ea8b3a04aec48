"""Other people's clients against `aerotool plant`: the harness of the issue-12 workflow tests.

A PX4 user's first scripts use MAVSDK-Python's asyncio API (`mavsdk` 3.x, gRPC to its bundled
`mavsdk_server`) or MAVProxy. The test environment holds MAVSDK 4.x (the native binding,
tests/system/test_mavsdk.py) under the same package name, so the asyncio client lives in its own
directory, as it would in a user's own environment: `client_env()` installs the pinned
`mavsdk==3.17.4` wheel there once (`pip install --target`, about 10 s, from PyPI) and every client
script runs as its own Python process with only that directory added to its path.

    with Plant() as plant:        # aerotool plant mission/field.toml --instance N --log ...
        out = run_mavsdk3(SCRIPT, plant)         # the script's stdout; AssertionError otherwise
    truth = plant.truth()                        # the plant's /truth records (dicts)

`System()` in a script gets a free gRPC port of its own. Scripts connect to `{system_address}`
(replaced by udpin://0.0.0.0:<14540+N>; other `{key}`s by `run_mavsdk3(..., key=value)`). Bounded
in time.

The workflows fly in real time (10-60 s each, mostly waiting), so they fly side by side: a
test's flight is a function marked `@flight_of("test_name")`, and the test asks for its result
with `flown(fn)`. The first `flown` starts every flight whose test was selected (tests/conftest.py
tells `select`) in a pool of `FLIGHT_WORKERS` threads, and waits for its own.

    @flight_of("test_takeoff")
    def _takeoff():
        with Plant() as plant:
            out = run_mavsdk3(SCRIPT, plant)
        return out, plant.truth()

    def test_takeoff():
        out, truth = flown(_takeoff)
        assert ...
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

from aerotool.wire import px4
from aerotool.wire.lifeline import preexec_die_with_parent

REPO = Path(__file__).resolve().parents[1]
MAVSDK3 = "mavsdk==3.17.4"
CLIENTS_DIR = Path(sys.prefix) / "clients"
FIELD = REPO / "mission" / "field.toml"
"""The README's world for other people's clients: `Plant()`'s mission."""


_INSTALL_LOCK = threading.Lock()
"""One pip at a time into CLIENTS_DIR: flights side by side would otherwise install the same
directory at once (and break it) on a fresh environment."""


def _installed(target: Path, stamp_text: str, pip_args: list[str]) -> Path:
    """target, holding what `pip install --target target *pip_args` installs (once: the stamp
    file says what is there)."""
    stamp = target / ".installed"
    with _INSTALL_LOCK:
        if stamp.exists() and stamp.read_text() == stamp_text:
            return target
        target.mkdir(parents=True, exist_ok=True)
        r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--upgrade",
                            "--target", str(target), *pip_args], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"installing {stamp_text} into {target} failed:\n"
                               f"{r.stderr[-2000:]}")
        stamp.write_text(stamp_text)
    return target


def client_env(name: str = "mavsdk3", requirement: str = MAVSDK3) -> Path:
    """The directory holding `requirement` for client processes, installed once."""
    return _installed(CLIENTS_DIR / name, requirement, [requirement])


_INSTANCE_LOCK = threading.Lock()
_TAKEN: set[int] = set()
"""The instances this process's plants hold (flights run side by side in threads)."""


def _take_instance(start: int) -> int:
    """The first instance from `start` on (130..529 in steps of 13, wrapping round) whose ports
    are free and that no other plant of this process holds."""
    slots = list(range(130, 530, 13))
    i = slots.index(start)
    with _INSTANCE_LOCK:
        for n in slots[i:] + slots[:i]:
            if n not in _TAKEN and px4.ports_free(n):
                _TAKEN.add(n)
                return n
    raise RuntimeError("no free SITL instance ports in 130..529")


class Plant:
    """`aerotool plant` in real time on a free PX4 SITL instance, with its MCAP log part."""

    def __init__(self, mission: str | None = None, tmp_path: Path | None = None,
                 extra: tuple[str, ...] = ()):
        # the README's world for other people's clients (the default mission's wall is 1 m north)
        mission = mission or str(FIELD)
        import tempfile
        # a start that differs between processes: parallel test runs on one machine do not all
        # probe (and race for) the same first instance
        self.n = _take_instance(130 + 13 * (os.getpid() % 30))
        self.dir = Path(tmp_path or tempfile.mkdtemp(prefix="aerotool-client-"))
        self.log = self.dir / f"plant-{self.n}.mcap"
        args = [sys.executable, "-m", "aerotool.cli", "plant", "--instance", str(self.n),
                "--log", str(self.log), "--quiet", *extra]
        if mission:
            args.insert(4, mission)
        self.args = args
        self.proc: subprocess.Popen | None = None
        self.stderr = ""

    @property
    def system_address(self) -> str:
        return f"udpin://0.0.0.0:{px4.CLIENT_API_PORT + self.n}"

    @property
    def gcs_port(self) -> int:
        """The UDP port the plant sends its GCS link to (QGroundControl's 14550 + N)."""
        return px4.GCS_PORT + self.n

    def __enter__(self) -> "Plant":
        env = dict(os.environ, PYTHONPATH=str(REPO))
        self.proc = subprocess.Popen(self.args, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE, text=True,
                                     preexec_fn=preexec_die_with_parent(os.getpid()))
        return self

    def stop(self) -> int:
        with _INSTANCE_LOCK:
            _TAKEN.discard(self.n)
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, self.stderr = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, self.stderr = self.proc.communicate()
        return self.proc.returncode

    def __exit__(self, *exc) -> None:
        rc = self.stop()
        if exc[0] is None:
            assert rc == 0, f"plant exited {rc}: {self.stderr[-2000:]}"

    def truth(self) -> list[dict]:
        """The /truth records of the plant's log part (after `stop`)."""
        from aerotool.runlog.reader import read_log
        return [m.message for m in read_log(self.log, ["/truth"]) if m.topic == "/truth"]


def run_mavsdk3(script: str, plant: Plant, timeout_s: float = 90.0, **fmt) -> str:
    """Run an asyncio MAVSDK script (`{system_address}` formatted in) as its own process.

    Returns its stdout; AssertionError with its output if it fails or overruns."""
    target = client_env()
    path = plant.dir / f"client-{abs(hash(script)) % 10**8}.py"
    text = textwrap.dedent(script).replace("{system_address}", plant.system_address)
    # each script its own mavsdk_server gRPC port: System()'s default 50051 is one per machine,
    # and a second client (or an orphaned server) there makes the next script hang
    text = text.replace("System()", f"System(port={_free_tcp_port()})")
    for key, value in fmt.items():
        text = text.replace("{" + key + "}", str(value))
    path.write_text(text)
    env = dict(os.environ, PYTHONPATH=str(target), PYTHONUNBUFFERED="1")
    # its own session: on a timeout the whole group goes, the script's mavsdk_server with it (a
    # leftover server keeps its UDP port and the next client's "Address in use")
    proc = subprocess.Popen([sys.executable, str(path)], cwd=plant.dir, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True,
                            preexec_fn=preexec_die_with_parent(os.getpid()))
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"client script overran {timeout_s:g} s:\n{out}\n{err}")
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)     # a server the script left behind
        except ProcessLookupError:
            pass
    assert proc.returncode == 0, f"client script exited {proc.returncode}:\n{out}\n{err}"
    return out



def _free_tcp_port() -> int:
    import socket
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


# ---------------------------------------------------------------------------------- MAVProxy
MAVPROXY = "MAVProxy==1.8.75"


def mavproxy_env() -> Path:
    """MAVProxy in its own directory for client processes, installed once: the package itself
    with the two libraries its console session imports (pyserial, defusedxml) besides
    pymavlink (the test environment's). Its other requirements (opencv-python, vtk, matplotlib,
    pynmeagps, quantized-mesh-tile: 1.3 GB) serve the map, the graphs and the GUI modules a
    console session does not load, so `--no-deps`."""
    return _installed(CLIENTS_DIR / "mavproxy", MAVPROXY,
                      ["--no-deps", MAVPROXY, "pyserial>=3.5", "defusedxml>=0.7"])


class MavProxy:
    """`mavproxy.py --master=udpin:...` on the plant's GCS link (as with QGroundControl's
    14550), driven through its console (stdin) and read on stdout line by line: `seen(text)`
    looks through everything it printed so far, `expect(pred)` waits for the next new line
    that `pred` accepts."""

    def __init__(self, plant: Plant):
        target = mavproxy_env()
        self.dir = plant.dir
        env = dict(os.environ, PYTHONPATH=str(target), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, str(target / "bin" / "mavproxy.py"),
             f"--master=udpin:127.0.0.1:{plant.gcs_port}", "--nowait",
             "--state-basedir", str(plant.dir)],
            cwd=plant.dir, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True, bufsize=1,
            preexec_fn=preexec_die_with_parent(os.getpid()))
        self.lines: queue.Queue[str] = queue.Queue()
        self.all: list[str] = []               # every line so far (the reader thread appends)
        self.out: list[str] = []               # the lines `expect` has looked at
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self.all.append(line)
            self.lines.put(line)

    def seen(self, text: str) -> bool:
        return any(text in ln for ln in list(self.all))

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pred, timeout_s: float = 30.0) -> str:
        """The first new output line with pred(line) true (AssertionError after timeout_s)."""
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError("MAVProxy: no expected line; output:\n"
                                     + "\n".join(self.out[-60:]))
            try:
                line = self.lines.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            self.out.append(line)
            if pred(line):
                return line

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("exit")
                self.proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()


# ------------------------------------------------------------------ flights side by side
FLIGHT_WORKERS = 4
"""Flights at once: each is a real-time plant (~5 % of a core) and a client (mavsdk_server or
MAVProxy, ~5-15 %); four keep two cores well below full."""
_FLIGHTS: dict = {}                # flight function -> its test's name
_SELECTED: set[str] | None = None  # the selected tests' names (None: not told: all)
_FUTURES: dict = {}
_POOL = None
_POOL_LOCK = threading.Lock()


def flight_of(test_name: str):
    """Mark a function as the flight of test `test_name` (see the module's docstring)."""
    def mark(fn):
        _FLIGHTS[fn] = test_name
        return fn
    return mark


def select(test_names) -> None:
    """The names of the tests this session runs (from conftest, after collection)."""
    global _SELECTED
    _SELECTED = set(test_names)


def flown(fn):
    """fn's return value, fn having flown in the pool next to the other selected flights (its
    exception, if it raised)."""
    global _POOL
    from concurrent.futures import ThreadPoolExecutor
    with _POOL_LOCK:
        if _POOL is None:
            _POOL = ThreadPoolExecutor(FLIGHT_WORKERS, thread_name_prefix="flight")
            for f, test in _FLIGHTS.items():
                if _SELECTED is None or test in _SELECTED:
                    _FUTURES[f] = _POOL.submit(f)
        if fn not in _FUTURES:
            _FUTURES[fn] = _POOL.submit(fn)
    return _FUTURES[fn].result()
