"""The page's HTTP and WebSocket server (aiohttp): the static page, the live stream, recorded runs,
the login and the operator commands.

Trust: the page and the stream are read-only and open to anyone who can reach the address (the
loopback by default). Commands need a login (the token of `[web] token_file`, exchanged for an
HTTP-only, SameSite=Strict session cookie) and a request from the page itself: the Host must be
one of the server's own names (a DNS-rebinding page names its own), and a POST or a WebSocket
upgrade must carry the Origin of the page. Without a login a command is refused with 401, from
another origin with 403, and nothing reaches the bus.

The live stream: every 1/rate s what is new on the bus is one JSON frame, encoded once for all
pages; each page has a queue of `[web] queue` frames that drops its oldest when the page falls
behind, and a page that takes nothing for `send_timeout` is disconnected. A slow page costs the
server its queue, nothing more.
"""
import asyncio
import collections
import hmac
import json
import os
import secrets
import sys
import time

from aiohttp import WSMsgType, web

from pendulum_web import model as M

COOKIE = "pendulum_web_session"
RUN_FILES = ("run.mcap", "run.lcmlog", "run.png", "summary.json", "web.png")
MAX_SESSIONS = 64
LOGIN_FAILURES_PER_MINUTE = 10


def log(msg):
    print("pendulum-web: " + msg, file=sys.stderr, flush=True)


def command_names():
    """{"fault-reset": value, ...}: operator_cmd_t's CMD_* as tools/ctl spells them."""
    return {name.lower().replace("_", "-"): value for value, name in M.COMMANDS.items()}


class Client:
    __slots__ = ("ws", "queue", "event", "dropped", "sent", "peer", "task")

    def __init__(self, ws, size, peer):
        self.ws = ws
        self.queue = collections.deque(maxlen=size)
        self.event = asyncio.Event()
        self.dropped = 0
        self.sent = 0
        self.peer = peer

    def push(self, frame):
        if len(self.queue) == self.queue.maxlen:
            self.dropped += 1
        self.queue.append(frame)
        self.event.set()


class Server:
    def __init__(self, settings, resolved, live_model, bus, static_dir, vendor_dir,
                 foxglove_port=None, run_name=None):
        self.s = settings
        self.r = resolved
        self.model = live_model
        self.bus = bus
        self.static_dir = static_dir
        self.vendor_dir = vendor_dir
        self.foxglove_port = foxglove_port
        self.run_name = run_name
        self.port = None
        self.clients = set()
        self.sessions = {}
        self.seq = 0
        self.ring = collections.deque(maxlen=max(2, int(2 * settings["web.rate"])))
        self.hello_cache = None
        self.run_cache = collections.OrderedDict()
        self.stats = collections.Counter()
        self.login_failures = collections.deque()
        self.commands = command_names()
        self.app = self._make_app()
        self.runner = None
        self.ticker = None

    # ---- the application ------------------------------------------------------------------
    def _make_app(self):
        app = web.Application(middlewares=[self._guard], client_max_size=64 * 1024)
        r = app.router
        r.add_get("/", self.index)
        r.add_get("/login", self.login_get)
        r.add_post("/api/login", self.login_post)
        r.add_post("/api/logout", self.logout)
        r.add_get("/api/session", self.session)
        r.add_get("/api/info", self.info)
        r.add_get("/api/health", self.health)
        r.add_get("/api/runs", self.runs)
        r.add_get("/api/runs/{name}", self.run_data)
        r.add_get("/runs/{name}/{file}", self.run_file)
        r.add_post("/api/command", self.command)
        r.add_get("/ws", self.websocket)
        r.add_static("/static/", self.static_dir, follow_symlinks=False)
        if self.vendor_dir and os.path.isdir(self.vendor_dir):
            r.add_static("/vendor/", self.vendor_dir, follow_symlinks=False)
        return app

    def own_hosts(self):
        """The Host values under which this server is itself."""
        p = self.port
        names = {"127.0.0.1", "localhost", "[::1]", self.s["web.listen"]}
        if ":" in self.s["web.listen"]:
            names.add(f"[{self.s['web.listen']}]")
        names |= set(self.r.allowed_hosts)
        return {f"{n}:{p}" for n in names} | ({n for n in names} if p == 80 else set())

    def origin_ok(self, request):
        origin = request.headers.get("Origin")
        if origin is None or origin == "null":
            return False
        return origin in {"http://" + h for h in self.own_hosts()}

    @web.middleware
    async def _guard(self, request, handler):
        if request.host not in self.own_hosts():
            self.stats["refused_host"] += 1
            return web.json_response({"error": f"unknown host {request.host!r} (allowed_hosts)"},
                                     status=403)
        resp = await handler(request)
        if not isinstance(resp, web.WebSocketResponse):
            h = resp.headers
            h.setdefault("X-Content-Type-Options", "nosniff")
            h.setdefault("Referrer-Policy", "no-referrer")
            h.setdefault("X-Frame-Options", "DENY")
            h.setdefault("Content-Security-Policy",
                         "default-src 'self'; img-src 'self' data:; style-src 'self'; "
                         "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; "
                         "form-action 'self'")
            if request.path.startswith("/api/"):
                h.setdefault("Cache-Control", "no-store")
        return resp

    # ---- sessions -------------------------------------------------------------------------
    def logged_in(self, request):
        sid = request.cookies.get(COOKIE)
        if not sid:
            return False
        exp = self.sessions.get(sid)
        if exp is None or exp < time.time():
            self.sessions.pop(sid, None)
            return False
        return True

    def _new_session(self, resp):
        while len(self.sessions) >= MAX_SESSIONS:
            self.sessions.pop(min(self.sessions, key=self.sessions.get))
        sid = secrets.token_urlsafe(32)
        life = self.s["web.session_hours"] * 3600
        self.sessions[sid] = time.time() + life
        resp.set_cookie(COOKIE, sid, max_age=int(life), httponly=True, samesite="Strict",
                        path="/")

    def _token_ok(self, token):
        now = time.monotonic()
        while self.login_failures and self.login_failures[0] < now - 60:
            self.login_failures.popleft()
        if len(self.login_failures) >= LOGIN_FAILURES_PER_MINUTE:
            return None  # too many wrong tokens: refused for a while, right or wrong
        if self.r.token is None or not isinstance(token, str):
            ok = False
        else:
            ok = hmac.compare_digest(token.encode(), self.r.token)
        if not ok:
            self.login_failures.append(now)
        return ok

    async def login_get(self, request):
        """The login link tools/demo prints: /login?token=T sets the session and goes to the
        page."""
        ok = self._token_ok(request.query.get("token", ""))
        if not ok:
            self.stats["login_refused"] += 1
            return web.Response(status=429 if ok is None else 401, content_type="text/plain",
                                text="login refused: wrong token, or none configured "
                                     "(web.token_file)\n")
        resp = web.HTTPSeeOther("/")
        self._new_session(resp)
        log(f"login from {request.remote}")
        raise resp

    async def login_post(self, request):
        if not self.origin_ok(request):
            return self._refuse(403, "cross-site request refused")
        try:
            body = await request.json()
        except (ValueError, UnicodeDecodeError):
            return self._refuse(400, "a JSON body {\"token\": ...} is expected")
        ok = self._token_ok(body.get("token") if isinstance(body, dict) else None)
        if not ok:
            self.stats["login_refused"] += 1
            return self._refuse(429 if ok is None else 401, "wrong token" if ok is not None
                                else "too many wrong tokens: wait a minute")
        resp = web.json_response({"login": True})
        self._new_session(resp)
        log(f"login from {request.remote}")
        return resp

    async def logout(self, request):
        if not self.origin_ok(request):
            return self._refuse(403, "cross-site request refused")
        self.sessions.pop(request.cookies.get(COOKIE, ""), None)
        resp = web.json_response({"login": False})
        resp.del_cookie(COOKIE, path="/")
        return resp

    async def session(self, request):
        return web.json_response({"login": self.logged_in(request),
                                  "can_login": self.r.token is not None})

    def _refuse(self, status, why):
        self.stats[f"refused_{status}"] += 1
        return web.json_response({"error": why}, status=status)

    # ---- pages and data -------------------------------------------------------------------
    async def index(self, request):
        return web.FileResponse(os.path.join(self.static_dir, "index.html"),
                                headers={"Cache-Control": "no-cache"})

    def meta(self):
        return {"modes": M.MODES, "faults": M.FAULTS, "commanders": M.COMMANDERS,
                "commands": [{"name": n, "value": v} for n, v in self.commands.items()],
                "drive_states": M.DRIVE_STATES, "bus_states": M.BUS_STATES,
                "link_faults": M.LINK_FAULTS, "geometry": self.r.geometry,
                "window": self.s["web.window"], "history": self.s["web.history"],
                "rate": self.s["web.rate"], "run": self.run_name,
                "foxglove_port": self.foxglove_port, "can_login": self.r.token is not None,
                "runs": bool(self.s["web.runs"])}

    async def info(self, request):
        return web.json_response(dict(self.meta(), login=self.logged_in(request)))

    async def health(self, request):
        return web.json_response({
            "ok": True, "clients": len(self.clients), "seq": self.seq,
            "dropped": self.stats["dropped"] + sum(c.dropped for c in self.clients),
            "disconnected_slow": self.stats["disconnected_slow"],
            "refused": {k: v for k, v in self.stats.items() if k.startswith("refused")},
            "messages": dict(self.model.counts), "malformed": dict(self.model.malformed),
            "commands_sent": self.bus.published, "rss_kb": _rss_kb()})

    def _run_dir(self, name):
        root = self.s["web.runs"]
        if not root or not name or name.startswith(".") or "/" in name or name != os.path.basename(name):
            return None
        d = os.path.join(root, name)
        return d if os.path.isdir(d) else None

    async def runs(self, request):
        root = self.s["web.runs"]
        out = []
        if root and os.path.isdir(root):
            for name in sorted(os.listdir(root), reverse=True):
                d = self._run_dir(name)
                if d is None or not os.path.exists(os.path.join(d, "run.lcmlog")):
                    continue
                entry = {"name": name, "files": [f for f in RUN_FILES
                                                 if os.path.exists(os.path.join(d, f))],
                         "mtime": os.stat(os.path.join(d, "run.lcmlog")).st_mtime,
                         "live": name == self.run_name and not os.path.exists(
                             os.path.join(d, "summary.json"))}
                try:
                    with open(os.path.join(d, "summary.json")) as fh:
                        run = json.load(fh).get("run", {})
                    entry["summary"] = {k: run.get(k) for k in (
                        "ok", "sim_seconds", "swingup_time", "rms_angle_last", "drive")}
                except (OSError, ValueError):
                    pass
                out.append(entry)
        return web.json_response({"runs": out})

    async def run_data(self, request):
        """A recorded run as the live page's data (every message of its log)."""
        d = self._run_dir(request.match_info["name"])
        if d is None or not os.path.exists(os.path.join(d, "run.lcmlog")):
            return self._refuse(404, "no such run")
        log_path = os.path.join(d, "run.lcmlog")
        key = (d, os.stat(log_path).st_mtime_ns, os.stat(log_path).st_size)
        body = self.run_cache.get(key)
        if body is None:
            body = await asyncio.get_running_loop().run_in_executor(None, self._load_run, d)
            self.run_cache[key] = body
            while len(self.run_cache) > 4:
                self.run_cache.popitem(last=False)
        return web.Response(body=body, content_type="application/json")

    def _load_run(self, d):
        import q8_decode
        from pendulum_web import settings as S
        ini = os.path.join(d, "pendulumd.ini")
        q8, geo = self.r.q8, self.r.geometry
        if os.path.exists(ini):
            # The run's own daemon settings, when the demo kept them.
            q8 = q8_decode.Q8Config.from_ini(ini)
            geo = S.geometry(ini)
        m = M.from_log(os.path.join(d, "run.lcmlog"), q8, self.s["web.chart_period"])
        snap = m.snapshot()
        snap["geometry"] = geo
        snap["run"] = os.path.basename(d)
        return json.dumps(snap, separators=(",", ":")).encode()

    async def run_file(self, request):
        d = self._run_dir(request.match_info["name"])
        f = request.match_info["file"]
        if d is None or f not in RUN_FILES or not os.path.isfile(os.path.join(d, f)):
            return self._refuse(404, "no such file")
        return web.FileResponse(os.path.join(d, f), headers={
            "Content-Disposition": f'attachment; filename="{os.path.basename(d)}-{f}"'})

    # ---- commands -------------------------------------------------------------------------
    async def command(self, request):
        if not self.origin_ok(request):
            return self._refuse(403, "cross-site request refused (Origin)")
        site = request.headers.get("Sec-Fetch-Site")
        if site is not None and site not in ("same-origin", "none"):
            return self._refuse(403, f"cross-site request refused (Sec-Fetch-Site: {site})")
        if not self.logged_in(request):
            return self._refuse(401, "log in to command the rig")
        if request.content_type != "application/json":
            return self._refuse(415, "application/json expected")
        try:
            body = await request.json()
            name = body["command"]
            value = self.commands[name]
        except (ValueError, UnicodeDecodeError, KeyError, TypeError):
            return self._refuse(400, "{\"command\": one of %s} expected" % ", ".join(self.commands))
        t_sent = int(time.time() * 1e6)
        self.bus.send_command(value)
        log(f"{name} from {request.remote}")
        wanted = M.COMMANDS[value]
        event = None
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end and event is None:
            await asyncio.sleep(0.02)
            with self.model.lock:
                for e in reversed(self.model.events):
                    if e["utime"] < t_sent - 1_000_000:
                        break
                    if e["kind"] == "mode" and e["command"] == wanted:
                        event = e
                        break
        return web.json_response({"sent": name, "event": event})

    # ---- the live stream ------------------------------------------------------------------
    async def websocket(self, request):
        if not self.origin_ok(request):
            return self._refuse(403, "cross-site WebSocket refused (Origin)")
        if len(self.clients) >= self.s["web.max_clients"]:
            return self._refuse(503, "too many pages connected (web.max_clients)")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096, compress=False)
        await ws.prepare(request)
        c = Client(ws, self.s["web.queue"], request.remote)
        hello, seq = self._hello(request)
        c.queue.append(hello)
        for s, frame in self.ring:
            if s > seq:
                c.queue.append(frame)
        c.event.set()
        self.clients.add(c)
        sender = asyncio.create_task(self._send(c))
        try:
            async for msg in ws:
                # The page sends nothing but pings; anything else is read and dropped.
                if msg.type == WSMsgType.ERROR:
                    break
        finally:
            self.clients.discard(c)
            self.stats["dropped"] += c.dropped
            sender.cancel()
            try:
                await sender
            except (asyncio.CancelledError, Exception):
                pass
        return ws

    def _hello(self, request):
        now = time.monotonic()
        if self.hello_cache is None or now - self.hello_cache[0] > 1.0:
            body = dict(self.meta(), type="hello", seq=self.seq, live=True,
                        snapshot=self.model.snapshot())
            self.hello_cache = (now, json.dumps(body, separators=(",", ":")), self.seq)
        text = self.hello_cache[1]
        # The login is the page's own: spliced in, not cached.
        flag = '{"login":%s,' % ("true" if self.logged_in(request) else "false")
        return flag + text[1:], self.hello_cache[2]

    async def _send(self, c):
        timeout = self.s["web.send_timeout"]
        try:
            while not c.ws.closed:
                await c.event.wait()
                c.event.clear()
                while c.queue:
                    frame = c.queue.popleft()
                    await asyncio.wait_for(c.ws.send_str(frame), timeout)
                    c.sent += 1
        except asyncio.TimeoutError:
            # Takes nothing: the connection goes (its queue with it).
            self.stats["disconnected_slow"] += 1
            log(f"a page at {c.peer} took nothing for {timeout:g} s: disconnected")
            await self._abort(c)
        except (ConnectionError, RuntimeError):
            await self._abort(c)

    @staticmethod
    async def _abort(c):
        tr = c.ws._req.transport if c.ws._req is not None else None
        if tr is not None:
            tr.abort()

    async def _tick(self):
        period = 1.0 / self.s["web.rate"]
        next_t = time.monotonic()
        while True:
            next_t += period
            await asyncio.sleep(max(0.0, next_t - time.monotonic()))
            if time.monotonic() - next_t > period:
                next_t = time.monotonic()  # fell behind: no burst to catch up
            new = self.model.take()
            if new is None:
                continue
            self.seq += 1
            frame = json.dumps(dict(new, type="frame", seq=self.seq, now=time.time()),
                               separators=(",", ":"))
            self.ring.append((self.seq, frame))
            for c in list(self.clients):
                c.push(frame)

    async def start(self, host, port):
        self.runner = web.AppRunner(self.app, access_log=None, handle_signals=False)
        await self.runner.setup()
        site = web.TCPSite(self.runner, host, port, reuse_address=True)
        await site.start()
        self.port = site._server.sockets[0].getsockname()[1]
        self.ticker = asyncio.create_task(self._tick())
        return self.port

    async def stop(self):
        if self.ticker:
            self.ticker.cancel()
        for c in list(self.clients):
            await c.ws.close()
        if self.runner:
            await self.runner.cleanup()


def _rss_kb():
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return None
