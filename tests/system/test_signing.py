"""MAVLink 2 signing through `aerotool fly`: with a key in the mission, the plant and the offboard
sign and check; a third sender's unsigned or wrongly signed commands and setpoints are dropped and
counted (HEARTBEAT allowed unsigned, as PX4 does), and the pair still flies the mission."""

import pytest
import os
import subprocess
import sys
import threading

from aerotool.wire import dialect, px4
from aerotool.runlog.log import read_log

CLI = [sys.executable, "-m", "aerotool.cli"]
mav_mod = dialect.module()


def _intruder(port: int, key: bytes | None, stop: threading.Event, sent: list):
    """Send disarm commands and zero-thrust setpoints to the plant until stopped."""
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mav_mod.MAVLink(None, srcSystem=1, srcComponent=191)    # impersonates the offboard
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 5
        mav.signing.timestamp = 1
    k = 0
    while not stop.wait(0.01):
        k += 1
        msgs = [mav_mod.MAVLink_command_long_message(1, 1, 400, 0, 0.0, 21196.0, 0, 0, 0, 0, 0),
                mav_mod.MAVLink_set_attitude_target_message(k, 1, 1, 128, [1, 0, 0, 0], 5.0,
                                                            5.0, 5.0, 0.0)]
        s.sendto(b"".join(m.pack(mav) for m in msgs), ("127.0.0.1", port))
        sent[0] += 2
    s.close()


@pytest.mark.flight
def test_signed_pair_flies_and_drops_a_third_senders_packets(tmp_path):
    key = os.urandom(32)
    (tmp_path / "pair.key").write_bytes(key)
    mission = tmp_path / "signed.toml"
    mission.write_text('[mission]\nname = "signed"\n[link]\nsigning_key_file = "pair.key"\n'
                       '[task]\nforce_duration_s = 3.0\n')
    inst = 6
    stop, sent = threading.Event(), [0]
    intruders = [threading.Thread(target=_intruder, args=(px4.PLANT_API_PORT + inst, k, stop, sent))
                 for k in (None, os.urandom(32))]     # unsigned, and signed with the wrong key
    for t in intruders:
        t.start()
    try:
        log = tmp_path / "signed.mcap"
        r = subprocess.run(CLI + ["fly", str(mission), "--log", str(log), "--quiet",
                                  "--instance", str(inst)],
                           cwd=tmp_path, capture_output=True, text=True, timeout=300)
    finally:
        stop.set()
        for t in intruders:
            t.join()
    assert r.returncode == 0, r.stderr          # the forced disarms never landed: it completed
    assert sent[0] > 200
    counters = [m.message for m in read_log(log, topics=["/plant/counters"])]
    assert counters and counters[-1]["unsigned_dropped"] > 100
    # the offboard's own (signed) setpoints were all taken: one per control period
    c = counters[-1]
    assert c["setpoints_accepted"] >= c["steps"] - 5
