"""The I/O-free gimbal manager, message by message (no sockets, no clock)."""

from __future__ import annotations

import math

import numpy as np
from _live import M, q_ned_from_frd

from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live import GimbalManager, ManagerConfig

NAN = float("nan")
VEH = new_encoder(1, 1)
GCS = new_encoder(245, 190)


def _att(t_stamp, yaw, yaw_rate=0.0, pitch=0.0, roll=0.0):
    q = q_ned_from_frd(yaw, pitch, roll)
    m = M.MAVLink_attitude_quaternion_message(int(round(t_stamp * 1000)), *q, 0.0, 0.0,
                                              yaw_rate, [0.0] * 4)
    m.pack(VEH)
    return m


def _cmd(*p, command=1000):
    m = M.MAVLink_command_long_message(1, 191, command, 0, *(list(p) + [0.0] * (7 - len(p))))
    m.pack(GCS)
    return m


def _manager(**kw):
    """A manager with the test's ground station (245/190) in primary control."""
    mgr = GimbalManager(ManagerConfig(**kw))
    mgr.handle(_cmd(-2, -2, -1, -1, command=1001), 0.0)
    return mgr


def _setpoints(out):
    return [m for m in out if m.get_type() == "GIMBAL_DEVICE_SET_ATTITUDE"]


def test_attitude_is_taken_at_its_own_time_stamp_not_at_arrival():
    # vehicle yawing at 1 rad/s; samples every 10 ms arrive 2..40 ms late (random jitter);
    # camera locked on azimuth 0, so the joint azimuth must be minus the vehicle's TRUE yaw
    # at the moment the set-point is made, however late each sample arrived
    rng = np.random.default_rng(0)
    w = 1.0
    mgr = _manager(rate=1000.0)
    mgr.handle(_cmd(-10, 0, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK), 0.0)
    errs, naive = [], []
    for k in range(300):
        t = k * 0.01
        late = 0.002 + rng.uniform(0.0, 0.038)
        arrival = 100.0 + t + late
        if _setpoints(mgr.handle(_att(t, w * t, yaw_rate=w), arrival)):
            true_yaw_now = w * (arrival - 100.0)
            errs.append(math.degrees(math.remainder(mgr.last_joint[0] + true_yaw_now,
                                                    2 * math.pi)))
            naive.append(math.degrees(w * late))  # the error of taking it at arrival
    errs = np.abs(np.array(errs[20:]))
    assert len(errs) > 150
    # only the least delay (2 ms, unobservable without time sync) remains: 0.11 deg
    assert errs.max() < 0.2
    assert np.percentile(naive[20:], 95) > 1.5  # taken at arrival: off by degrees


def test_a_vehicle_clock_slower_than_ours_is_followed():
    # issue 24: ArduCopter SITL on a loaded machine ran 0.2-0.5 % slower than real time. A
    # vehicle yawing at 0.2 rad/s (12 deg/s, a circle) whose clock runs 0.5 % slow, samples
    # at 100 Hz arriving 2..5 ms late: the joint azimuth of an earth-locked camera must be
    # minus the vehicle's true yaw when the set-point is made, as in its own world (its
    # clock) at that moment; a sample taken as older than it is gets propagated too far
    rng = np.random.default_rng(1)
    w, slow = 0.2, 0.005
    mgr = _manager(rate=1000.0)
    mgr.handle(_cmd(-10, 0, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK), 0.0)
    errs = []
    for k in range(2000):  # 20 s
        t = k * 0.01  # the vehicle's time stamp
        late = 0.002 + rng.uniform(0.0, 0.003)
        arrival = 100.0 + t / (1.0 - slow) + late
        if _setpoints(mgr.handle(_att(t, w * t, yaw_rate=w), arrival)):
            true_yaw_now = w * (t + late * (1.0 - slow))
            errs.append(math.degrees(math.remainder(mgr.last_joint[0] + true_yaw_now,
                                                    2 * math.pi)))
    errs = np.abs(np.array(errs[200:]))
    assert len(errs) > 1500
    # the least delay (2 ms: 0.023 deg) and at most 0.5 % of the 1 s window (5 ms: 0.057)
    assert errs.max() < 0.1, errs.max()


def test_attitude_loss_neutral_flags_and_recovers():
    mgr = _manager(on_attitude_loss="neutral", rate=50.0)
    mgr.handle(_cmd(-30, 20, NAN, NAN, 0), 0.0)
    out = []
    for k in range(50):
        out += mgr.handle(_att(k * 0.01, 0.4), k * 0.01) + mgr.update(k * 0.01)
    sp = _setpoints(out)[-1]
    assert not sp.flags & M.GIMBAL_DEVICE_FLAGS_NEUTRAL
    out = []
    for k in range(50, 150):  # 1 s without attitude
        out += mgr.update(k * 0.01)
    texts = [m.text for m in out if m.get_type() == "STATUSTEXT"]
    assert any("no vehicle attitude" in t for t in texts)
    st = [m for m in out if m.get_type() == "GIMBAL_MANAGER_STATUS"][-1]
    assert mgr.attitude_lost and st.flags & M.GIMBAL_MANAGER_FLAGS_NEUTRAL
    assert _setpoints(out)[-1].flags & M.GIMBAL_DEVICE_FLAGS_NEUTRAL
    out = mgr.handle(_att(1.5, 0.4), 1.5) + mgr.update(1.52)
    assert any("attitude received" in m.text for m in out if m.get_type() == "STATUSTEXT")
    st = [m for m in out if m.get_type() == "GIMBAL_MANAGER_STATUS"]
    assert not mgr.attitude_lost
    assert not _setpoints(mgr.update(1.6) + mgr.handle(_att(1.6, 0.4), 1.6))[-1].flags & \
        M.GIMBAL_DEVICE_FLAGS_NEUTRAL


def test_filters_smooth_a_noisy_attitude():
    # a level vehicle with 0.3 deg attitude noise; the set-point jitter shrinks with a filter
    rng = np.random.default_rng(1)
    noise = np.radians(0.3) * rng.standard_normal((400, 3))
    spread = {}
    for kind in ("none", "paper", "cv"):
        mgr = _manager(filter=kind, rate=100.0)
        mgr.handle(_cmd(-20, 0, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK), 0.0)
        el = []
        for k in range(400):
            y, p, r = noise[k]
            for _sp in _setpoints(mgr.handle(_att(k * 0.01, 1.0 + y, pitch=p, roll=r),
                                             k * 0.01)):
                # the joint pitch that was commanded is what the filter changes
                el.append(mgr.last_joint[1])
        spread[kind] = np.std(el[100:])
    assert spread["paper"] < 0.5 * spread["none"]
    assert spread["cv"] < 0.8 * spread["none"]


def test_roi_relative_to_home_without_home_fails_with_a_reason_and_asks_for_it():
    mgr = GimbalManager(ManagerConfig())
    m = M.MAVLink_command_int_message(1, 191, M.MAV_FRAME_GLOBAL_RELATIVE_ALT, 195, 0, 0,
                                      0, NAN, NAN, NAN, 473977000, 85456000, 10.0)
    m.pack(GCS)
    out = mgr.handle(m, 0.0)
    ack = [o for o in out if o.get_type() == "COMMAND_ACK"]
    assert ack[0].result == M.MAV_RESULT_FAILED
    assert any("home" in o.text for o in out if o.get_type() == "STATUSTEXT")
    req = [o for o in out if o.get_type() == "COMMAND_LONG"]
    assert req and req[0].command == 512 and req[0].param1 == 242
    assert (req[0].target_system, req[0].target_component) == (1, 1)
    # once HOME_POSITION is heard, the same command is accepted
    h = M.MAVLink_home_position_message(473970000, 85450000, 500000, 0, 0, 0, [1, 0, 0, 0],
                                        0, 0, 0)
    h.pack(VEH)
    mgr.handle(h, 0.1)
    out = mgr.handle(m, 0.2)
    assert [o.result for o in out if o.get_type() == "COMMAND_ACK"] == [M.MAV_RESULT_ACCEPTED]
    assert mgr.control.alt == 510.0  # home 500 m MSL + 10 m


def test_status_line_and_json(tmp_path, capsys):
    import json

    from steadyaim.cli.serve import stderr_console
    from steadyaim.live import Service, ServiceConfig

    st = tmp_path / "s.json"
    svc = Service(ServiceConfig(autopilot="udpin:127.0.0.1:0", gcs=["udpin:127.0.0.1:0"],
                                gimbal="sim",
                                status_json=str(st), status_line=True), console=stderr_console)
    try:
        svc.step(0.0)
        svc._status(1e9)
    finally:
        svc.close()
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "autopilot:--" in line and "gcs0:--" in line and "neutral" in line
    d = json.loads(st.read_text())
    assert d["mode"] == "neutral" and d["links"]["gcs0"]["connected"] is False
    assert d["attitude_lost"] is True


def _closed_loop(mgr_mount, dev_mount, seconds=1.0):
    """Manager + sim device in process on a manual clock; the device's last boresight (ENU)."""
    from steadyaim.live import SimGimbalDevice

    mgr = _manager(mount=mgr_mount, pitch_min=-2.3, pitch_max=2.3)
    dev = SimGimbalDevice(mount=dev_mount)
    enc_m, enc_d = new_encoder(1, 191), new_encoder(1, 154)
    mgr.handle(_cmd(-20, 70, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK), 0.0)
    last = None
    for k in range(int(seconds * 1000)):
        t = k * 1e-3
        if k % 10 == 0:  # vehicle at 100 Hz: yaw 40 deg, pitch 6, roll -4
            a = _att(t, math.radians(40), pitch=math.radians(6), roll=math.radians(-4))
            for o in mgr.handle(a, t):
                o.pack(enc_m)
                dev.handle(o, t)
            dev.handle(a, t)
        for o in mgr.update(t):
            o.pack(enc_m)
            dev.handle(o, t)
        for o in dev.update(t):
            o.pack(enc_d)
            mgr.handle(o, t)
            if o.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS":
                last = o
    return last, mgr


def test_the_mount_file_installation_is_compensated(tmp_path):
    from steadyaim.io.mountfile import MountSpec, load_mount_file, write_mount_file

    write_mount_file(tmp_path / "MOUNT.toml", MountSpec(math.radians(3.0), math.radians(-2.0),
                                                          math.radians(1.5)))
    mount = load_mount_file(tmp_path / "MOUNT.toml").angles
    want = np.array([math.sin(math.radians(70)) * math.cos(math.radians(20)),
                     math.cos(math.radians(70)) * math.cos(math.radians(20)),
                     -math.sin(math.radians(20))])

    def err(status):
        from _live import boresight_ned

        n, e, d = boresight_ned(status.q)
        got = np.array([e, n, -d])
        return math.degrees(math.acos(np.clip(got @ want, -1, 1)))

    st, mgr = _closed_loop(mount, mount)  # the manager knows the device's installation
    assert err(st) < 0.1
    assert math.degrees(mgr.pointing_error()) < 0.1
    st, _ = _closed_loop((0.0, 0.0, 0.0), mount)  # it does not: off by about the mount
    assert 1.0 < err(st) < 5.0


def _event_loop(att_hz, rate, seconds=10.0, jitter=0.002, drift=1e-4, seed=0, stamps=None,
                timer_at=None):
    """The service's loop on a manual clock: samples arrive (late by 1-3 ms, the vehicle's
    clock 1e-4 slow; or at ``stamps``), update() runs at next_deadline(); a command at an
    odd moment sets the schedule's phase. (set-points from samples, from the timer; the
    times of the timer's appended to ``timer_at``)."""
    rng = np.random.default_rng(seed)
    mgr = _manager(rate=rate)
    if stamps is None:
        stamps = np.arange(0.0, seconds, 1.0 / att_hz) * (1 + drift)
    arrivals = stamps + 0.001 + rng.uniform(0.0, jitter, stamps.size)
    cmd_at, i, now, by_sample, by_timer = 0.0137, 0, 0.0, 0, 0
    while now < seconds:
        nxt = mgr.next_deadline(now)
        arr = arrivals[i] if i < arrivals.size else math.inf
        if cmd_at is not None and cmd_at <= min(arr, nxt):
            now, cmd_at = cmd_at, None
            mgr.handle(_cmd(-10, 0, NAN, NAN, M.GIMBAL_MANAGER_FLAGS_YAW_LOCK), now)
        elif arr <= nxt:
            now = arr
            by_sample += len(_setpoints(mgr.handle(_att(stamps[i], 0.0, yaw_rate=0.1), now)))
            i += 1
        else:
            now = max(nxt, now + 1e-5)
            n = len(_setpoints(mgr.update(now)))
            by_timer += n
            if n and timer_at is not None:
                timer_at.append(now)
    return by_sample, by_timer


def test_setpoints_are_computed_on_the_sample_that_makes_them_due():
    # issue 22 item 9: with the timer's phase set by a command, 94-99 % of the set-points
    # waited for the timer; the sample that makes one due computes it now, at the rate
    for att_hz, rate in ((50, 50), (100, 50), (60, 50), (100, 100)):
        s, t = _event_loop(att_hz, rate)
        assert s / (s + t) > 0.99, (att_hz, rate, s, t)
        assert abs((s + t) / 10.0 - rate) < 0.02 * rate
    # attitude slower than the rate: the timer interpolates between samples, at the rate
    s, t = _event_loop(50, 1000, seconds=2.0)
    assert abs((s + t) / 2.0 - 1000) < 10


def test_a_gap_in_the_attitude_stream_does_not_hand_the_setpoints_to_the_timer():
    # a pause in the stream (one lost sample, or 100 ms: the autopilot's link, the sender
    # restarting) that resumes at another phase: the gap is one interval among the last
    # few, not the stream's rate, so the samples keep computing the set-points (the gap
    # counted in a running mean took the timer for ~20 samples, each ~12 ms late, bench_live)
    period = 0.02
    resume, end = 1.0, 2.0
    for gap in (2 * period, 0.1, 0.5):
        for phase in np.linspace(0.0, period, 8, endpoint=False):
            before = np.arange(0.0, resume - gap + 1e-9, period)  # last at resume - gap
            stamps = np.concatenate([before, np.arange(resume + phase, end, period)])
            timer_at: list = []
            _event_loop(50, 50, seconds=end, stamps=stamps, timer_at=timer_at)
            after = [t for t in timer_at if t > resume + phase + 0.003]  # its first arrived
            assert after == [], (gap, phase, len(after))
