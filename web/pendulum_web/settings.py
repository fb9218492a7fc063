"""pendulum-web's settings: one table for the INI file, --set, --help and --check-config, in the
project's INI format and error style (tools/lib/pendulum_ini.py: `file:line: section.key:
reason`, exit status 78)."""
import ipaddress
import os

import pendulum_auth
import pendulum_ini
from pendulum_ini import ConfigError, Key, Table

TABLE = Table([
    Key("web", "listen", "string", "127.0.0.1",
        "address the page's HTTP server and the Foxglove server listen on (loopback by default: "
        "another address puts the console on that network)"),
    Key("web", "port", "int", "8080", "TCP port of the page (0: any free port, printed at start)",
        0, 65535),
    Key("web", "foxglove_port", "int", "8765",
        "TCP port of the Foxglove WebSocket server (0: any free port, -1: none)", -1, 65535),
    Key("web", "token_file", "string", "",
        "the console's login token (16 to 4096 bytes, mode 600; a name without '/' is a systemd "
        "credential in $CREDENTIALS_DIRECTORY); empty: no login, the page is read-only"),
    Key("web", "key_file", "string", "",
        "the bus key that signs operator commands (the daemon's auth.key_file; same rules); "
        "empty: unsigned"),
    Key("web", "lcm_url", "string", "", "LCM URL (empty: $LCM_DEFAULT_URL or liblcm's default)"),
    Key("web", "runs", "string", "",
        "folder of recorded runs (tools/demo's runs/: one folder per run with run.lcmlog) that "
        "the page can open; empty: none"),
    Key("web", "daemon_config", "string", "/etc/pendulum/pendulumd.ini",
        "the daemon's INI file: the card's conventions ([q8]), the track ([limits], [homing]) "
        "and the rod ([model]) the page draws to"),
    Key("web", "rate", "double", "60", "updates pushed to each page per second", 1, 60, "Hz"),
    Key("web", "history", "double", "60",
        "seconds kept for a page that connects and for scrolling back", 10, 600, "s"),
    Key("web", "window", "double", "10", "seconds the strip charts show", 1, 120, "s"),
    Key("web", "chart_period", "double", "0.004",
        "the card's samples kept for the charts at most this often (the drawing uses every one)",
        0, 0.1, "s"),
    Key("web", "queue", "int", "64",
        "updates queued for one page; a page that falls behind loses the oldest", 2, 4096,
        "updates"),
    Key("web", "max_clients", "int", "200", "pages connected at once (more are refused, 503)",
        1, 10000),
    Key("web", "send_timeout", "double", "5",
        "a page that takes no data for this long is disconnected", 0.5, 120, "s"),
    Key("web", "foxglove_backlog", "int", "256",
        "messages queued for one Foxglove client; the oldest goes first", 16, 100000, "messages"),
    Key("web", "allowed_hosts", "string", "",
        "host names besides the listen address, localhost and 127.0.0.1 under which the page "
        "may be reached (comma-separated; a request naming another is refused: DNS rebinding)"),
    Key("web", "session_hours", "double", "12", "a login lasts this long", 0.01, 720, "h"),
])

_LCM_SCHEMES = ("udpm", "mpudpm", "file", "memq", "tcpq")


def lcm_url_reason(url):
    """None, or why `url` is not an LCM URL liblcm would take (the C side's check, lighter)."""
    if not url:
        return None
    scheme, sep, _ = url.partition("://")
    if not sep or scheme not in _LCM_SCHEMES:
        return f"'{url}' is not an LCM URL ({', '.join(s + '://' for s in _LCM_SCHEMES)})"
    return None


class Resolved:
    """What the settings name, loaded and checked: secrets, the daemon's conventions."""

    def __init__(self, s):
        self.s = s
        self.token = None
        self.key = None
        self.q8 = None
        self.geometry = None
        self.allowed_hosts = []


def check(s):
    """Every check of the start, without opening a socket. @return Resolved; raises
    ConfigError against the line that set the key at fault."""
    import q8_decode
    r = Resolved(s)
    try:
        ipaddress.ip_address(s["web.listen"])
    except ValueError:
        raise s.fail("web.listen", f"'{s['web.listen']}' is not an IP address") from None
    why = lcm_url_reason(s["web.lcm_url"])
    if why:
        raise s.fail("web.lcm_url", why)
    for name, attr in (("web.token_file", "token"), ("web.key_file", "key")):
        if s[name]:
            try:
                secret = pendulum_auth.load_key(s[name])
            except pendulum_auth.KeyError_ as e:
                raise s.fail(name, str(e)) from None
            if attr == "token":
                # A token is typed or pasted: its trailing newline is not part of it.
                secret = secret.strip()
                if len(secret) < pendulum_auth.KEY_MIN:
                    raise s.fail(name, f"a token is at least {pendulum_auth.KEY_MIN} characters")
            setattr(r, attr, secret)
    if s["web.runs"] and not os.path.isdir(s["web.runs"]):
        raise s.fail("web.runs", f"{s['web.runs']}: not a folder")
    try:
        r.q8 = q8_decode.Q8Config.from_ini(s["web.daemon_config"])
        r.geometry = geometry(s["web.daemon_config"])
    except ConfigError as e:
        if e.where == s["web.daemon_config"] or e.where == "default":
            raise s.fail("web.daemon_config", f"{e.where}: {e.msg}") from None
        raise
    r.allowed_hosts = [h.strip() for h in s["web.allowed_hosts"].split(",") if h.strip()]
    return r


def geometry(daemon_ini):
    """The track, its end stops and the rod as the daemon's settings say, for drawing to scale.
    The rod is drawn as a uniform one: twice `model.ls` (pivot to its centre of gravity)."""
    v = pendulum_ini.read_file(daemon_ini)
    n = pendulum_ini.number
    return {"track_limit": n(v, "limits", "track_limit", 0),
            "track_half": n(v, "limits", "track_half", 0),
            "end_stop": n(v, "homing", "stop", 0),
            "rod_cg": n(v, "model", "ls", 0),
            "force_max": n(v, "limits", "force_max", 0),
            "source": os.path.abspath(daemon_ini)}
