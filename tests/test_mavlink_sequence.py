"""MAVLink sequence numbers of what steadyaim sends, read back with pymavlink.

pymavlink advances a sender's ``seq`` only in ``send()``, not in ``pack()``; a component
that packs must advance it itself, or every frame has sequence 0 and a ground station
(MAVProxy, pymavlink's own ``mav_loss``) counts ~100 % link loss.
"""

from __future__ import annotations

import time

from _live import FakeVehicle, Gcs, M, serve

from steadyaim.io.mavlink.codec import new_encoder
from steadyaim.live.outputs import pack_next


def test_pack_next_counts_up_modulo_256():
    enc = new_encoder(1, 191)
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    seqs = []
    for k in range(300):
        buf = pack_next(M.MAVLink_heartbeat_message(18, 8, 0, k, 4, 3), enc)
        seqs += [m.get_seq() for m in parser.parse_buffer(buf) or []]
    assert seqs == [k % 256 for k in range(300)]


def test_every_link_sees_each_component_count_up_without_gaps():
    # two ground stations; only the first sends commands, so the manager's ACKs go to its
    # link alone: the second must still see the manager's own sequence without a gap
    with serve(duration=30.0, gcs=2) as (_proc, ap, (g1, g2)):
        with FakeVehicle(ap, rate=50.0):
            a, b = Gcs(g1), Gcs(g2, 250, 190)
            try:
                assert a.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 5.0)
                assert b.wait(lambda m: m.get_type() == "GIMBAL_MANAGER_STATUS", 5.0)
                seen = {a: {}, b: {}}
                end = time.monotonic() + 4.0
                n = 0
                while time.monotonic() < end:
                    if n % 20 == 0:
                        a.mav.command_long_send(1, 191, 512, 0, 280, 0, 0, 0, 0, 0, 0)
                    n += 1
                    for g in (a, b):
                        m = g.conn.recv_match(blocking=True, timeout=0.01)
                        if m is not None and m.get_srcSystem() == 1:
                            seen[g].setdefault(m.get_srcComponent(), []).append(m.get_seq())
                for g in (a, b):
                    for comp in (191, 154):  # the manager and the simulated device
                        s = seen[g].get(comp, [])
                        assert len(s) > 10, (comp, len(s))
                        gaps = [(y - x) % 256 for x, y in zip(s, s[1:])]
                        assert set(gaps) == {1}, (comp, sorted(set(gaps)))
                # (pymavlink's own mav_loss may count the forwarded vehicle's frames: its
                # ACKs to the manager are routed to the manager only, a gap on these links)
            finally:
                a.close()
                b.close()
