"""Faults and security of ``steadyaim serve``: signing, fuzzed frames, a flood, signals, --record.

One signed service (``STEADYAIM_SIGNING_KEY=PASSPHRASE --require-signing gcs``) with an external
gimbal link read as raw UDP (frames counted by their header, so the test keeps up with a
flood), a pymavlink vehicle, and pymavlink ground stations with the right key, a wrong key
and none.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import time

import pytest
from _live import FakeVehicle, Gcs, M, serve

from steadyaim.io.mavlink import Router, load_signing_key, parse_frames
from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.io.mavlink.link import LinkStats, new_parser
from steadyaim.io.mavlink.signing import key_from_env
from steadyaim.live import GimbalManager, ManagerConfig, SimGimbalDevice

PASS = "correct horse battery staple"
KEY = hashlib.sha256(PASS.encode()).digest()  # MAVProxy's `signing setup` key
NAN = float("nan")


_HOSTILE = r"""
import socket, sys, time
path, g1, g2, ap = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
secs = float(sys.argv[5])
data = open(path, "rb").read()
frames, i = [], 0
while i < len(data):
    n = int.from_bytes(data[i:i + 2], "little"); frames.append(data[i + 2:i + 2 + n]); i += 2 + n
flood, fuzz = frames[0], frames[1:]
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
t0 = time.monotonic(); n_flood = 0; k = 0
while time.monotonic() - t0 < secs:
    # 1e4 msg/s of valid traffic on one ground-station link, fuzz on every link
    target = int((time.monotonic() - t0) * 1e4)
    while n_flood < target:
        s.sendto(flood, ("127.0.0.1", g2)); n_flood += 1
    for _ in range(12):
        s.sendto(fuzz[k % len(fuzz)], ("127.0.0.1", (g1, g2, ap)[k % 3])); k += 1
    time.sleep(0.001)
print(n_flood, k)
"""


_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux


class RawDevice:
    """The gimbal link as a raw UDP socket: GIMBAL_DEVICE_SET_ATTITUDE frames and their
    arrival times as the kernel stamped them (SO_TIMESTAMPNS), so that this process
    waiting for a CPU on a loaded machine does not show up as gaps in serve's output."""

    def __init__(self, port):
        self.s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.s.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        self.s.settimeout(0.02)
        self.addr = ("127.0.0.1", port)
        enc = new_encoder(1, 154, key=KEY)
        self.hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GIMBAL, 8, 0, 0, 4, 3).pack(enc)
        info = M.MAVLink_gimbal_device_information_message(
            0, b"t", b"raw", b"", 1, 1, 0, 0, 0, 0, 0, -2.3, 2.3, -math.pi, math.pi, 0)
        self.info = info.pack(enc)
        self.s.sendto(self.hb, self.addr)
        self.s.sendto(self.info, self.addr)

    def setpoint_times(self, seconds):
        out = []
        end = time.monotonic() + seconds
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() > next_hb:
                self.s.sendto(self.hb, self.addr)
                next_hb = time.monotonic() + 0.5
            try:
                data, anc, _flags, _addr = self.s.recvmsg(65536, 256)
            except TimeoutError:
                continue
            stamp = time.time()
            for level, kind, raw in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 16:
                    sec, nsec = struct.unpack("qq", raw[:16])
                    stamp = sec + nsec * 1e-9
            # one datagram = one frame here; v2 header: magic fd, msgid at bytes 7..9
            if len(data) > 10 and data[0] == 0xFD and \
                    int.from_bytes(data[7:10], "little") == 284:
                out.append(stamp)
        return out

    def close(self):
        self.s.close()


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp("faults")
    status = d / "status.json"
    with serve("--gimbal", "udpin:127.0.0.1:0",
               "--require-signing", "gcs", "--status-json", str(status),
               "--record", str(d / "rec"), duration=60.0, env={"STEADYAIM_SIGNING_KEY": PASS},
               gcs=2) as (proc, ap, (g1, g2)):
        with FakeVehicle(ap, lambda t: (0.5, 0.02, -0.01), rate=100.0) as veh:
            dev = RawDevice(proc.ports["gimbal"])
            good = Gcs(g1, 245, 190, key=KEY)
            try:
                assert good.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 5.0)
                yield proc, veh, dev, good, g1, g2, status, ap
            finally:
                dev.close()
                good.close()


def _status(path):
    for _ in range(40):
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            time.sleep(0.05)
    raise AssertionError("no status json")


def test_signing_key_from_passphrase_and_file(tmp_path):
    (tmp_path / "k.txt").write_text(PASS + "\n")
    assert load_signing_key(str(tmp_path / "k.txt")) == KEY
    assert key_from_env({"STEADYAIM_SIGNING_KEY": PASS}) == KEY
    assert key_from_env({}) is None
    raw = os.urandom(32)
    (tmp_path / "k.bin").write_bytes(raw)
    assert load_signing_key(str(tmp_path / "k.bin")) == raw
    (tmp_path / "k.hex").write_text(raw.hex() + "\n")
    assert load_signing_key(str(tmp_path / "k.hex")) == raw


def test_signing_key_path_that_is_no_regular_file_is_refused(tmp_path):
    """A path that exists but is no regular file is an error naming it, not a passphrase
    made of its name (``--signing-key /dev/zero`` used to sign with sha256(b"/dev/zero"))."""
    from _fuzz import unreadable

    os.mkfifo(tmp_path / "fifo")
    for path, kind in (("/dev/zero", "a device"), (str(tmp_path), "a directory"),
                       (str(tmp_path / "fifo"), "a FIFO")):
        with pytest.raises(ValueError, match=f"--signing-key-file {path} is {kind}, not a"):
            load_signing_key(path)
    with unreadable("k.bin", os.urandom(32)) as p:
        with pytest.raises(ValueError, match=f"--signing-key-file {p}: permission denied"):
            load_signing_key(str(p))


def test_signed_link_accepts_signed_drops_and_counts_the_rest(rig):
    proc, veh, dev, good, g1, g2, status, ap = rig
    ack = good.command(512, 280)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    # what the service sends is signed with the key (pymavlink checked the signature:
    # this connection rejects unsigned and wrongly signed frames)
    good.conn.mav.signing.allow_unsigned_callback = lambda *_: False
    m = good.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 2.0)
    assert m is not None and m.get_msgbuf()[2] & 1
    before = _status(status)["links"]["gcs1"]
    unsigned = Gcs(g2, 246, 190)
    wrong = Gcs(g2, 247, 190, key=hashlib.sha256(b"wrong").digest())
    try:
        assert unsigned.command(512, 280, tries=1, timeout=0.7) is None
        assert wrong.command(512, 280, tries=1, timeout=0.7) is None
        time.sleep(1.2)  # the status file is rewritten each second
        after = _status(status)["links"]["gcs1"]
        assert after["unsigned_dropped"] > before["unsigned_dropped"]
        assert after["badsig_dropped"] > before["badsig_dropped"]
        assert after["require_signing"] and not _status(status)["links"]["autopilot"][
            "require_signing"]
    finally:
        unsigned.close()
        wrong.close()


def _frames(n, seed):
    """``n`` hostile datagrams: random bytes, truncated, bad-CRC and mutated valid frames."""
    rng = random.Random(seed)
    # signed by a stream of its own: intact copies must not replay-block the good GCS stream
    enc = new_encoder(246, 191, key=KEY, link_id=7)
    valid = [
        M.MAVLink_command_long_message(1, 191, 1000, 0, -10, 5, NAN, NAN, 0, 0, 0).pack(enc),
        M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(enc),
        M.MAVLink_gimbal_manager_set_attitude_message(1, 191, 0, 0, [1, 0, 0, 0], NAN, NAN,
                                                      NAN).pack(enc),
    ]
    out = []
    for i in range(n):
        k = i % 4
        v = bytearray(rng.choice(valid))
        if k == 0:
            out.append(rng.randbytes(rng.randint(1, 300)))
        elif k == 1:
            out.append(bytes(v[: rng.randint(1, len(v) - 1)]))
        elif k == 2:
            v[-14 if v[2] & 1 else -2] ^= 0xFF
            out.append(bytes(v))
        else:
            for _ in range(rng.randint(1, 4)):
                v[rng.randrange(len(v))] = rng.randrange(256)
            out.append(bytes(v))
    return out


def test_fuzzed_frames_never_raise_in_parser_router_or_components():
    # 1e5 hostile frames through the very objects the service uses, in process: the
    # parser never raises, and whatever decodes goes through routing and both components
    parser = new_parser(key=KEY, require_signing=False)
    stats = LinkStats()
    router = Router()
    mgr = GimbalManager(ManagerConfig())
    dev = SimGimbalDevice()
    router.add("a")
    router.add("b")
    n_ok = 0
    t = 0.0
    for data in _frames(100_000, 1):
        for m in parse_frames(parser, data, stats):
            n_ok += 1
            router.destinations(m, "a")
            mgr.handle(m, t)
            dev.handle(m, t)
        t += 1e-4
    assert stats.bad_frames > 50_000
    # the manager still works: a valid command is handled and ACKed
    enc = new_encoder(245, 190)
    cmd = M.MAVLink_command_long_message(1, 191, 512, 0, 280, 0, 0, 0, 0, 0, 0)
    cmd.pack(enc)
    out = mgr.handle(cmd, t)
    assert [o.get_type() for o in out] == ["COMMAND_ACK", "GIMBAL_MANAGER_INFORMATION"]


def test_random_field_values_in_valid_frames_never_raise():
    # valid CRCs with hostile contents: NaN, inf, zero and huge quaternions, any flags
    rng = random.Random(7)
    enc = new_encoder(245, 190)
    mgr = GimbalManager(ManagerConfig())
    vals = [NAN, math.inf, -math.inf, 0.0, 1e38, -1e38, -1.0, -2.0, -3.0, 154.0, 1.0]

    def f():
        return rng.choice(vals) if rng.random() < 0.6 else rng.uniform(-1e3, 1e3)

    att = M.MAVLink_attitude_quaternion_message(0, 1, 0, 0, 0, 0, 0, 0, [0] * 4)
    att.pack(new_encoder(1, 1))
    mgr.handle(att, 0.0)
    for i in range(10_000):
        k = i % 5
        if k == 0:
            m = M.MAVLink_command_long_message(1, 191, rng.choice([1000, 1001, 195, 197, 198, 512]),
                                               0, *[f() for _ in range(7)])
        elif k == 1:
            m = M.MAVLink_command_int_message(1, 191, rng.randrange(20), 195 if i % 2 else 1000,
                                              0, 0, f(), f(), f(), f(),
                                              rng.randrange(-2**31, 2**31),
                                              rng.randrange(-2**31, 2**31), f())
        elif k == 2:
            m = M.MAVLink_gimbal_manager_set_attitude_message(1, 191, rng.randrange(2**16), 0,
                                                              [f() for _ in range(4)], f(), f(),
                                                              f())
        elif k == 3:
            m = M.MAVLink_gimbal_manager_set_pitchyaw_message(1, 191, rng.randrange(2**16), 0,
                                                              f(), f(), f(), f())
        else:
            m = M.MAVLink_global_position_int_message(0, rng.randrange(-2**31, 2**31),
                                                      rng.randrange(-2**31, 2**31),
                                                      rng.randrange(-2**31, 2**31), 0, 0, 0, 0, 0)
        m.pack(enc)
        mgr.handle(m, i * 1e-3)
        for o in mgr.update(i * 1e-3):
            if o.get_type() == "GIMBAL_DEVICE_SET_ATTITUDE":
                assert all(math.isfinite(x) for x in o.q)


def test_fuzz_and_flood_on_links_do_not_stall_the_control_output(rig, tmp_path):
    proc, veh, dev, good, g1, g2, status, ap = rig
    assert good.command(1001, -2, -2, -1, -1).result == M.MAV_RESULT_ACCEPTED
    base = dev.setpoint_times(1.0)
    assert len(base) >= 40  # 50 Hz default
    frames = _frames(20_000, 2)
    flood_frame = M.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(new_encoder(246, 190))
    blob = tmp_path / "frames.bin"
    with open(blob, "wb") as f:
        for fr in [flood_frame] + frames:
            f.write(len(fr).to_bytes(2, "little") + fr)
    # the hostile sender is its own process, so this one only listens
    hostile = subprocess.Popen([sys.executable, "-c", _HOSTILE, str(blob), str(g1), str(g2),
                                str(ap), "3.0"], stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(0.5)
        during = dev.setpoint_times(2.0)
        out = hostile.communicate(timeout=10)[0]
    finally:
        if hostile.poll() is None:
            hostile.kill()
            hostile.wait()
    sent = [int(x) for x in out.split()]
    assert sent[0] > 10_000
    assert len(during) >= 0.8 * 2 * 50, f"{len(during)} set-points in 2 s under flood"
    gaps = [b - a for a, b in zip(during, during[1:])]
    assert max(gaps) < 0.2
    # and the service still answers a signed command
    assert good.command(512, 280).result == M.MAV_RESULT_ACCEPTED
    assert proc.poll() is None


def test_sigint_ends_the_service_cleanly_and_record_gives_a_tlog_info_reads(rig, capsys):
    proc, *_, status, _ap = rig
    # run alone (or first on an xdist worker) the rig has just started: let the recording
    # hold a second of the vehicle's 100 Hz attitude first (bounded)
    end = time.monotonic() + 10.0
    while time.monotonic() < end and _status(status).get("uptime_s", 0.0) < 1.5:
        time.sleep(0.1)
    proc.send_signal(signal.SIGINT)
    assert proc.wait(5) == 0
    assert "uptime_s" in _status(status)  # the final status was written
    logs = list(status.parent.glob("rec/*.tlog"))
    assert len(logs) == 1
    from steadyaim.cli import main

    capsys.readouterr()
    assert main(["info", "--json", str(logs[0])]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "tlog"
    from steadyaim.io.logs import load_log

    log = load_log(logs[0])
    assert len(log) > 50
    # the fake vehicle's attitude (yaw 0.5 rad, pitch 0.02, roll -0.01), read back
    assert abs(math.remainder(float(log.yaw[-1]) - 0.5, 2 * math.pi)) < 1e-4
    assert abs(float(log.pitch[-1]) - 0.02) < 1e-4 and abs(float(log.roll[-1]) + 0.01) < 1e-4


def test_require_signing_all_drops_an_unsigned_autopilot_and_takes_a_signed_one(tmp_path):
    """``--require-signing all``: the autopilot link is guarded too. An unsigned vehicle's
    attitude is dropped and counted (the manager keeps reporting no attitude); the same
    vehicle signed with the key is taken."""
    status = tmp_path / "status.json"
    (tmp_path / "key").write_text(PASS)
    with serve("--signing-key-file", str(tmp_path / "key"), "--require-signing", "all",
               "--status-json", str(status), duration=30.0) as (proc, ap, (g1,)):
        with FakeVehicle(ap, lambda t: (0.3, 0.0, 0.0), rate=50.0):
            time.sleep(2.5)  # the status file is rewritten each second
            st = _status(status)
        assert st["links"]["autopilot"]["require_signing"]
        assert st["links"]["autopilot"]["unsigned_dropped"] > 50
        assert st["attitude_lost"] is True
        with FakeVehicle(ap, lambda t: (0.3, 0.0, 0.0), rate=50.0, key=KEY):
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                time.sleep(0.3)
                st = _status(status)
                if st["attitude_lost"] is False:
                    break
        assert st["attitude_lost"] is False, st["links"]["autopilot"]
