"""Other people's clients against `aerotool plant`: the harness of the issue-12 workflow tests.

A PX4 user's first scripts use MAVSDK-Python's asyncio API (`mavsdk` 3.x, gRPC to its bundled
`mavsdk_server`) or MAVProxy. The test environment holds MAVSDK 4.x (the native binding,
tests/test_mavsdk.py) under the same package name, so the asyncio client lives in its own
directory, as it would in a user's own environment: `client_env()` installs the pinned
`mavsdk==3.17.4` wheel there once (`pip install --target`, about 10 s, from PyPI) and every client
script runs as its own Python process with only that directory added to its path.

    with Plant() as plant:        # aerotool plant mission/field.toml --instance N --log ...
        out = run_mavsdk3(SCRIPT, plant)         # the script's stdout; AssertionError otherwise
    truth = plant.truth()                        # the plant's /truth records (dicts)

`System()` in a script gets a free gRPC port of its own. Scripts connect to `{system_address}` (replaced by udpin://0.0.0.0:<14540+N>; other `{key}`s by
`run_mavsdk3(..., key=value)`). Bounded in time.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

from wirelog import px4

REPO = Path(__file__).resolve().parents[1]
MAVSDK3 = "mavsdk==3.17.4"
CLIENTS_DIR = Path(sys.prefix) / "clients"
FIELD = REPO / "mission" / "field.toml"
"""The README's world for other people's clients: `Plant()`'s mission."""


def client_env(name: str = "mavsdk3", requirement: str = MAVSDK3) -> Path:
    """The directory holding `requirement` for client processes, installed once."""
    target = CLIENTS_DIR / name
    stamp = target / ".installed"
    if stamp.exists() and stamp.read_text() == requirement:
        return target
    target.mkdir(parents=True, exist_ok=True)
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--upgrade", "--target",
                        str(target), requirement], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"installing {requirement} into {target} failed:\n{r.stderr[-2000:]}")
    stamp.write_text(requirement)
    return target


class Plant:
    """`aerotool plant` in real time on a free PX4 SITL instance, with its MCAP log part."""

    def __init__(self, mission: str | None = None, tmp_path: Path | None = None,
                 extra: tuple[str, ...] = ()):
        # the README's world for other people's clients (the default mission's wall is 1 m north)
        mission = mission or str(FIELD)
        import tempfile
        # a start that differs between processes: parallel test runs on one machine do not all
        # probe (and race for) the same first instance
        self.n = px4.free_instance(130 + 13 * (os.getpid() % 30), 530, 13)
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
                                     stderr=subprocess.PIPE, text=True)
        return self

    def stop(self) -> int:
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
        from wirelog.reader import read_log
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
                            start_new_session=True)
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
