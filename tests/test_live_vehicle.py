"""The MAVLink vehicle player (`replay LOG --mavlink`, `simulate --mavlink`) and the live
quaternion helpers, against independent references (scipy, the log's own record)."""

from __future__ import annotations

import socket
from pathlib import Path

import numpy as np
import pytest
from _live import M, bound_udp_socket
from scipy.spatial.transform import Rotation

from steadyaim.conventions import C_ENU_FROM_NED
from steadyaim.geometry.rotations import attitude_from_quat, quat_from_attitude
from steadyaim.io.logs import load_log
from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.io.mavlink.link import new_parser, parse_frames
from steadyaim.live.vehicle import player_from_log

LOG = Path(__file__).parent / "data" / "px4" / "sample_log_small.ulg"


def test_the_live_fast_quaternion_paths_match_scipy():
    """The one-message paths the manager and the device call (check=False), against
    scipy: C_body_from_geo = P R(q)ᵀ P with P = C_ENU_FROM_NED, R(q) = C_ned_from_frd."""
    P = np.asarray(C_ENU_FROM_NED)
    for q in Rotation.random(200, random_state=4).as_quat():  # xyzw
        wxyz = (float(q[3]), float(q[0]), float(q[1]), float(q[2]))  # as MAVLink hands it
        want = P @ Rotation.from_quat(q).as_matrix().T @ P
        C = attitude_from_quat(wxyz, check=False)
        np.testing.assert_allclose(C, want, atol=1e-12)
        back = quat_from_attitude(C, check=False)
        assert type(back) is tuple and len(back) == 4
        back = np.array(back)
        assert min(np.abs(back - wxyz).max(), np.abs(back + wxyz).max()) < 1e-12
        assert back[0] >= 0.0
    with pytest.raises(ValueError):
        attitude_from_quat((0.0, 0.0, 0.0, 0.0), check=False)
    with pytest.raises(ValueError):
        attitude_from_quat((float("nan"), 0.0, 0.0, 1.0), check=False)


def test_player_messages_carry_the_log_attitude_and_positions():
    log = load_log(LOG)
    p = player_from_log(log)
    enc = new_encoder(1, 1)
    parser = new_parser()
    att, pos = [], []
    for m in p.due(p.duration + 1.0):
        for d in parse_frames(parser, m.pack(enc)):
            if d.get_type() == "ATTITUDE_QUATERNION":
                att.append(d)
            elif d.get_type() == "GLOBAL_POSITION_INT":
                pos.append(d)
    assert len(att) == len(log)
    # scipy's aerospace ZYX of the sent quaternion is the log's yaw/pitch/roll
    q = np.array([[a.q2, a.q3, a.q4, a.q1] for a in att])
    ypr = Rotation.from_quat(q).as_euler("ZYX")
    d = np.angle(np.exp(1j * (ypr[:, 0] - log.yaw)))
    assert np.abs(d).max() < 1e-6
    np.testing.assert_allclose(ypr[:, 1], log.pitch, atol=1e-6)
    np.testing.assert_allclose(ypr[:, 2], log.roll, atol=1e-6)
    # time stamps are the log's (ms from the first sample)
    t = np.array([a.time_boot_ms for a in att]) * 1e-3
    np.testing.assert_allclose(t, log.time - log.time[0], atol=1e-3)
    # positions: the log's valid ones (1e-7 deg, mm)
    assert pos
    ms = np.round((log.time - log.time[0]) * 1000).astype(int)
    for m in pos:
        (i,) = np.nonzero(ms == m.time_boot_ms)
        assert log.position_valid[i[0]]
        assert abs(m.lat * 1e-7 - log.lat_deg[i[0]]) < 1e-7
        assert abs(m.lon * 1e-7 - log.lon_deg[i[0]]) < 1e-7
        assert abs(m.alt * 1e-3 - log.alt_m[i[0]]) < 1e-3


def test_player_answers_commands_so_clients_do_not_stall():
    p = player_from_log(load_log(LOG))
    enc = new_encoder(245, 190)
    req = M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
    req.pack(enc)
    (ack,) = p.handle(req, 0.0)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    home = M.MAVLink_command_long_message(1, 1, 512, 0, 242, 0, 0, 0, 0, 0, 0)
    home.pack(enc)
    out = p.handle(home, 0.0)
    assert [o.get_type() for o in out] == ["COMMAND_ACK", "HOME_POSITION"]


def test_simulate_mavlink_plays_the_simulated_flight(capsys, tmp_path):
    from steadyaim.cli import main

    # the shipped 'weak' scenario with a short lead-in (1 s + 1 s window at 100 Hz)
    src = (Path(__file__).parents[1] / "src" / "steadyaim" / "scenarios" / "weak.toml")
    text = src.read_text().replace("lead_in_s = 15.0", "lead_in_s = 1.0")
    assert "lead_in_s = 1.0" in text
    scn_file = tmp_path / "short.toml"
    scn_file.write_text(text)
    s = bound_udp_socket()
    port = s.getsockname()[1]
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    try:
        assert main(["simulate", str(scn_file), "--duration", "1", "--mavlink",
                     f"udpout:127.0.0.1:{port}", "--speed", "10"]) == 0
        s.settimeout(0.2)
        parser = new_parser()
        n = 0
        while True:
            try:
                data = s.recv(65536)
            except TimeoutError:
                break
            n += sum(m.get_type() == "ATTITUDE_QUATERNION" for m in parse_frames(parser, data))
    finally:
        s.close()
    assert n == round((1.0 + 1.0) * 100.0)  # every sample of the 2 s flight at 100 Hz, once


def test_mavlink_option_errors_are_one_line_exit_2(capsys):
    from steadyaim.cli import main

    assert main(["replay", str(LOG), "--mavlink", "bogus:1"]) == 2
    assert "--mavlink" in capsys.readouterr().err
    assert main(["replay", str(LOG)]) == 2
    assert "--target" in capsys.readouterr().err
    assert main(["serve", "--autopilot", "udpin:127.0.0.1:99999"]) == 2
    assert "--autopilot" in capsys.readouterr().err
    assert main(["serve", "--autopilot", "udpin:127.0.0.1:14550", "--require-signing",
                 "gcs"]) == 2
    assert "--signing-key" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["serve"])
