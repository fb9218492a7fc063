"""Shared parts of the web view's tests: a tools/demo run started as tools/demo starts it, its
first lines read (the run's name, the URLs), a recorder on its bus from outside (inside the
demo's network namespace, as tools/ctl --demo joins it), HTTP requests with a chosen Origin and
Host, and a Foxglove WebSocket client."""
import json
import os
import queue
import re
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import lcm

import demo_join
import pendulum_bus as bus
import pendulum_testlib as tl

DEMO = os.path.join(tl.source_dir(), "tools", "lib", "demo.py")
FOXGLOVE_SUBPROTOCOL = "foxglove.sdk.v1"


class DemoRun:
    """tools/demo's demo.py as a child, its output read line by line on a thread of its own."""

    def __init__(self, out, *args):
        self.out = out
        env = dict(os.environ)
        self.p = subprocess.Popen([sys.executable, DEMO, "--build", tl.build_dir(), "--out", out,
                                   *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, env=env)
        self.lines = []
        self.q = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.p.stdout:
            self.lines.append(line.rstrip("\n"))
            self.q.put(line.rstrip("\n"))

    def wait_line(self, pattern, timeout):
        """The first match of `pattern` in the output (seen already or coming), or fails."""
        rx = re.compile(pattern)
        t_end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < t_end:
            for line in self.lines[seen:]:
                m = rx.search(line)
                if m:
                    return m
            seen = len(self.lines)
            if self.p.poll() is not None and self.q.empty():
                break
            try:
                self.q.get(timeout=0.1)
            except queue.Empty:
                pass
        raise AssertionError(f"no line matching {pattern!r}:\n" + "\n".join(self.lines[-40:]))

    def output(self):
        return "\n".join(self.lines)

    def wait(self, timeout):
        return self.p.wait(timeout=timeout)

    def stop(self):
        if self.p.poll() is None:
            self.p.terminate()
            try:
                self.p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()


class BusWatch:
    """A recorder of every message on a demo's bus, from outside: its LCM socket inside the
    demo's namespace, pumped on a thread of its own."""

    def __init__(self, info):
        with demo_join.joined(info["netns"]):
            self.lc = lcm.LCM(info.get("lcm_url") or bus.LCM_URL)
            self.rec = bus.Recorder(self.lc)
        self.stopping = False
        self.t = threading.Thread(target=self._run, daemon=True)
        self.t.start()

    def _run(self):
        while not self.stopping:
            self.rec.pump(0.1)

    def count(self, channel):
        return self.rec.counts.get(channel, 0)

    def close(self):
        self.stopping = True
        self.t.join(timeout=2)
        self.rec.close()


def http(url, method="GET", body=None, origin=None, host=None, cookie=None, timeout=10):
    """(status, headers, parsed JSON or text) of one request with the given Origin and Host."""
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    if origin:
        req.add_header("Origin", origin)
    if host:
        req.add_header("Host", host)
    if cookie:
        req.add_header("Cookie", cookie)
    try:
        with urllib.request.urlopen(req, timeout=timeout) as r:
            status, headers, raw = r.status, r.headers, r.read()
    except urllib.error.HTTPError as e:
        status, headers, raw = e.code, e.headers, e.read()
    try:
        return status, headers, json.loads(raw)
    except ValueError:
        return status, headers, raw.decode(errors="replace")


def login_cookie(base, token):
    """A session cookie from the page's own login (POST /api/login with the page's Origin)."""
    status, headers, _ = http(base + "api/login", "POST", {"token": token}, origin=base.rstrip("/"))
    assert status == 200, status
    m = re.search(r"pendulum_web_session=([^;]+)", headers.get("Set-Cookie", ""))
    assert m, headers
    return "pendulum_web_session=" + m.group(1)


async def foxglove_flow(port, topic, timeout=10.0):
    """The Foxglove WebSocket protocol's first steps against a server: serverInfo, advertise
    (with `topic` among the channels), subscribe, and one message data frame of that channel.
    @return (serverInfo, the advertised channel, the first message's payload)."""
    import struct

    import aiohttp
    async with aiohttp.ClientSession() as s:
        async with s.ws_connect(f"http://127.0.0.1:{port}/", protocols=(FOXGLOVE_SUBPROTOCOL,),
                                timeout=aiohttp.ClientWSTimeout(ws_close=5)) as ws:
            assert ws.protocol == FOXGLOVE_SUBPROTOCOL, ws.protocol
            info, channel = None, None
            t_end = time.monotonic() + timeout
            while channel is None and time.monotonic() < t_end:
                m = await ws.receive(timeout=timeout)
                assert m.type == aiohttp.WSMsgType.TEXT, m
                d = json.loads(m.data)
                if d["op"] == "serverInfo":
                    info = d
                elif d["op"] == "advertise":
                    for c in d["channels"]:
                        if c["topic"] == topic:
                            channel = c
            assert info is not None and channel is not None, (info, channel)
            await ws.send_str(json.dumps({"op": "subscribe",
                                          "subscriptions": [{"id": 1, "channelId": channel["id"]}]}))
            while time.monotonic() < t_end:
                m = await ws.receive(timeout=timeout)
                if m.type == aiohttp.WSMsgType.BINARY and m.data[0] == 0x01:
                    sub, ts = struct.unpack_from("<IQ", m.data, 1)
                    assert sub == 1, sub
                    return info, channel, json.loads(m.data[13:]), ts
            raise AssertionError("no message data frame from the Foxglove server")
