"""pendulum-web under load and bad input, beside a real-time run (the daemon and the simulator
on the wall clock): first a window with one browser page (headless Chromium) and nothing else,
then the same window with 100 WebSocket clients on the page's server and 100 on the Foxglove
one, clients that stop reading, and malformed and oversized WebSocket frames on both.

Asserted (not speed): both servers stay up and answer, every reader is served, pendulum-web's
memory stays bounded (under 100 MB more with 200 clients and 6 that stopped reading), the rod stays up, the daemon's overruns in
the loaded window are within 2 of the quiet one's. Reported (the benchmark, never failed on):
the bus-to-page latency the browser measured (each card sample's utime to the moment the page
drew it) p50/p99 in both windows, and the daemon's compute and wake-up figures side by side;
written to build/web-figures.json."""
import asyncio
import base64
import json
import os
import socket
import subprocess
import time

import numpy as np
import pytest

import pendulum_hil as hil
import pendulum_testlib as tl
import web_browser
import web_testlib as wt
from pendulum_testlib import private_netns  # noqa: F401 (the module's own namespace)

WINDOW = 8.0
CLIENTS = 100
pytestmark = pytest.mark.skipif(web_browser.missing() is not None,
                                reason=str(web_browser.missing()))


def raw_ws(port, path="/", protocol=None, origin=None):
    """A WebSocket handshake on a plain socket (to send what no library would). @return it."""
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [f"GET {path} HTTP/1.1", f"Host: 127.0.0.1:{port}", "Upgrade: websocket",
             "Connection: Upgrade", f"Sec-WebSocket-Key: {key}", "Sec-WebSocket-Version: 13"]
    if protocol:
        lines.append(f"Sec-WebSocket-Protocol: {protocol}")
    if origin:
        lines.append(f"Origin: {origin}")
    s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    head = s.recv(4096)
    assert b" 101 " in head.split(b"\r\n")[0], head[:200]
    # A tiny receive buffer: a client that stops reading stalls the sender soon.
    return s


def bad_frames():
    """Frames a browser never sends: unmasked, a reserved opcode, a length of 2^63-1, a
    control frame of 200 bytes, invalid UTF-8 text, a 1 MiB text message."""
    mask = b"\x01\x02\x03\x04"
    big = b"x" * (1 << 20)
    return [b"\x81\x05hello",
            b"\x83\x80" + mask,
            b"\x82\xff\x7f\xff\xff\xff\xff\xff\xff\xff" + mask,
            b"\x89\xfe\x00\xc8" + mask + b"p" * 200,
            b"\x81\x82" + mask + bytes(a ^ b for a, b in zip(b"\xff\xfe", mask)),
            b"\x81\xff" + (len(big)).to_bytes(8, "big") + mask + big]


def send_bad(port, protocol=None, origin=None):
    sent = 0
    for f in bad_frames():
        s = raw_ws(port, "/ws" if origin else "/", protocol, origin)
        try:
            s.sendall(f)
            sent += 1
            s.settimeout(2)
            try:
                s.recv(4096)  # the server's close, or nothing
            except OSError:
                pass
        except OSError:
            sent += 1  # the server closed it mid-frame
        finally:
            s.close()
    return sent


async def readers(url_ws, n, headers=None, protocols=(), seconds=WINDOW):
    """n clients that read everything for `seconds`. @return messages read by each."""
    import aiohttp
    counts = [0] * n

    async def one(i, s):
        async with s.ws_connect(url_ws, headers=headers, protocols=protocols,
                                max_msg_size=64 << 20) as ws:
            if protocols:
                # Foxglove: subscribe to every channel advertised.
                while True:
                    m = await ws.receive(timeout=10)
                    d = json.loads(m.data)
                    if d["op"] == "advertise":
                        await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": k + 1, "channelId": c["id"]}
                            for k, c in enumerate(d["channels"])]}))
                        break
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                try:
                    await ws.receive(timeout=max(0.01, t_end - time.monotonic()))
                    counts[i] += 1
                except asyncio.TimeoutError:
                    break
    async with aiohttp.ClientSession() as s:
        await asyncio.gather(*(one(i, s) for i in range(n)))
    return counts


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])


def window_figures(rec, t0, t1):
    """The daemon's figures over [t0, t1] (monotonic), from its PENDULUM_CTRL messages."""
    ctrl = [c for c in rec.ctrl if t0 * 1e6 <= c.utime - rec.offset <= t1 * 1e6]
    assert len(ctrl) >= 5, len(ctrl)
    return {"overruns": int(ctrl[-1].overruns - ctrl[0].overruns),
            "compute_p99_us_max": float(max(c.compute_p99_us for c in ctrl)),
            "compute_mean_us": float(np.mean([c.compute_mean_us for c in ctrl])),
            "compute_max_us": float(max(c.compute_max_us for c in ctrl)),
            "latency_p99_us_max": float(max(c.latency_p99_us for c in ctrl)),
            "sample_to_force_p99_us_max": float(max(c.sample_to_force_p99_us for c in ctrl))}


def page_latency(driver, since):
    lat = driver.execute_script("return window.pendulumStats.latency_ms.slice(arguments[0])",
                                since)
    n = driver.execute_script("return window.pendulumStats.latency_ms.length")
    a = np.array(lat)
    return ({"n": len(a), "p50_ms": float(np.percentile(a, 50)),
             "p99_ms": float(np.percentile(a, 99)), "max_ms": float(a.max())} if len(a) else
            {"n": 0}), n


def test_load_and_bad_input(tmp_path):
    out = str(tmp_path)
    with hil.HilRun(tl.build_dir(), out, duration=60,
                    sim_sets=["sim.rt_priority=40"]) as run:
        run.rec.offset = int(time.time() * 1e6) - int(time.monotonic() * 1e6)
        run.start()
        assert run.wait_until(lambda: run.rec.mode() == hil.MODES["BALANCE"], 15), \
            run.rec.mode_history()
        ready = os.path.join(out, "web.ready")
        web = tl.Proc([tl.binary("pendulum-web"), "--set", "web.port=0", "--set",
                       "web.foxglove_port=0", "--set", "web.send_timeout=2", "--set",
                       f"web.daemon_config={os.path.join(tl.source_dir(), 'daemon', 'pendulumd.ini')}",
                       "--ready-file", ready], name="pendulum-web", log_dir=out)
        assert run.wait_until(lambda: os.path.exists(ready) or not web.alive(), 20), web.output()
        info = json.load(open(ready))
        url, port, fox = info["url"], info["port"], info["foxglove_port"]
        origin = url.rstrip("/")
        figs = {}
        with web_browser.Browser() as b:
            b.driver.get(url)
            assert run.wait_until(lambda: b.driver.execute_script(
                "return window.pendulumStats.latency_ms.length") > 100, 15)
            run.rec.pump(1.0)
            rss0 = rss_kb(web.pid)
            # The quiet window: the one page.
            _, mark = page_latency(b.driver, 0)
            t0 = time.monotonic()
            run.rec.pump(WINDOW)
            t1 = time.monotonic()
            figs["quiet"] = window_figures(run.rec, t0, t1)
            figs["quiet"]["page_latency"], mark = page_latency(b.driver, mark)

            # The loaded window: 100 readers on each server, stalled clients, bad frames.
            stalled = [raw_ws(port, "/ws", origin=origin) for _ in range(3)]
            for s in stalled:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
            stalled_fox = [raw_ws(fox, "/", wt.FOXGLOVE_SUBPROTOCOL) for _ in range(3)]

            async def load():
                return await asyncio.gather(
                    readers(url.replace("http", "ws") + "ws", CLIENTS, {"Origin": origin}),
                    readers(f"ws://127.0.0.1:{fox}/", CLIENTS, protocols=(wt.FOXGLOVE_SUBPROTOCOL,)),
                    asyncio.to_thread(send_bad, port, None, origin),
                    asyncio.to_thread(send_bad, fox, wt.FOXGLOVE_SUBPROTOCOL))

            t2 = time.monotonic()
            page, foxc, bad_page, bad_fox = asyncio.run(load())
            t3 = time.monotonic()
            rss1 = rss_kb(web.pid)
            run.rec.pump(0.5)
            figs["loaded"] = window_figures(run.rec, t2, t3)
            figs["loaded"]["page_latency"], mark = page_latency(b.driver, mark)
            errors = b.console_errors()
        st, _, health = wt.http(url + "api/health")
        for s in stalled + stalled_fox:
            s.close()
        tr = [m for m in run.rec.truth if t2 * 1e6 <= m.utime - run.rec.offset <= t3 * 1e6]
        max_angle = max(abs(float(hil.wrap(m.x[1]))) for m in tr)
        alive_fox = asyncio.run(wt.foxglove_flow(fox, "PENDULUM_CTRL"))
        assert web.alive(), web.output()[-2000:]
        web.stop()
    figs.update({
        "clients": CLIENTS, "page_messages_min": min(page), "foxglove_messages_min": min(foxc),
        "bad_frames_sent": [bad_page, bad_fox], "rss_kb": [rss0, rss1],
        "disconnected_slow": health.get("disconnected_slow"), "max_angle_loaded": max_angle})
    print(json.dumps(figs, indent=1))
    with open(os.path.join(tl.build_dir(), "web-figures.json"), "w") as fh:
        json.dump(figs, fh, indent=1)
    q, l = figs["quiet"], figs["loaded"]
    print(f"bus-to-page latency p50/p99: {q['page_latency'].get('p50_ms', 0):.1f}/"
          f"{q['page_latency'].get('p99_ms', 0):.1f} ms alone, "
          f"{l['page_latency'].get('p50_ms', 0):.1f}/{l['page_latency'].get('p99_ms', 0):.1f} ms "
          f"with {CLIENTS}+{CLIENTS} clients; daemon compute p99 {q['compute_p99_us_max']:.0f} / "
          f"{l['compute_p99_us_max']:.0f} us, overruns {q['overruns']} / {l['overruns']}")
    assert st == 200 and health["ok"], health
    assert alive_fox[2]["mode_name"] == "BALANCE"
    assert errors == [], errors
    # Every reader was served (a loaded server serves each less often: its queue drops the
    # oldest), none was cut off.
    assert min(page) >= 10 and min(foxc) >= 10, (min(page), min(foxc))
    assert rss1 - rss0 < 100_000, (rss0, rss1)
    assert max_angle < 0.2, max_angle
    assert l["overruns"] <= q["overruns"] + 2, figs
