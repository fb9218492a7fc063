"""The project's INI format on the Python side, by the rules of common/src/config.c: `[section]`,
`key = value`, comments from ';' or '#' at the start of a line or after a blank, a value in
double quotes taken as it stands (escapes \\\\ \\" \\n \\t \\r \\xHH), only a regular file of at
most 1 MiB. Errors name the place as the C programs do, `file:line: section.key: reason`, and a
program stops with exit status 78 (EX_CONFIG).

Two uses:
- `Table`: the settings of a Python program (pendulum-web), one table driving the file,
  `--set`, `--help` and `--check-config`, as `daemon/src/settings.c` drives the daemon's.
- `read_file`: another program's file read as it stands (the daemon's `[q8]` conventions), each
  value with the line that set it, so that a bad value is reported against that line.
"""
import math
import os
import stat

EX_CONFIG = 78
EX_USAGE = 64
FILE_MAX = 1 << 20


class ConfigError(Exception):
    """A configuration that may not be used: `where` is "file:line", "--set ..." or "default",
    the message "section.key: reason"."""

    def __init__(self, where, msg):
        super().__init__(f"{where}: {msg}")
        self.where = where
        self.msg = msg


def _blank(ch):
    return ch in " \t"


def _only_comment(s):
    s = s.lstrip(" \t")
    return s == "" or s[0] in ";#"


def _unquote(s):
    """(value, None) of a quoted value starting at s[0] == '"', or (None, reason)."""
    out = []
    i = 1
    while True:
        if i >= len(s):
            return None, "the closing quote is missing"
        ch = s[i]
        i += 1
        if ch == '"':
            break
        if ch == "\\":
            if i >= len(s):
                return None, "the closing quote is missing"
            ch = s[i]
            i += 1
            if ch in '\\"':
                pass
            elif ch == "n":
                ch = "\n"
            elif ch == "t":
                ch = "\t"
            elif ch == "r":
                ch = "\r"
            elif ch == "x":
                h = s[i:i + 2]
                if len(h) != 2 or any(c not in "0123456789abcdefABCDEF" for c in h):
                    return None, "\\x needs two hex digits"
                ch = chr(int(h, 16))
                i += 2
                if ch == "\0":
                    return None, "\\x00: a value cannot hold a NUL byte"
            else:
                return None, "unknown escape (use \\\\, \\\", \\n, \\t, \\r or \\xHH)"
        out.append(ch)
    if not _only_comment(s[i:]):
        return None, "text after the closing quote"
    return "".join(out), None


def parse_text(name, text):
    """Yields (line, section, key, value) for each assignment of `text`, a file named `name`;
    raises ConfigError at the first line that is not one."""
    if text.startswith("\ufeff"):
        text = text[1:]
    section = ""
    for lineno, line in enumerate(text.split("\n"), 1):
        if "\0" in line:
            raise ConfigError(f"{name}:{lineno}", "a NUL byte: not a text file")
        s = line.lstrip(" \t").rstrip(" \t\r")
        if not s or s[0] in ";#":
            continue
        if s[0] == "[":
            close = s.find("]")
            if close < 0 or not _only_comment(s[close + 1:]):
                raise ConfigError(f"{name}:{lineno}", "not a 'key = value' line or a [section]")
            section = s[1:close].strip(" \t")
            continue
        eq = s.find("=")
        key = s[:eq].strip(" \t") if eq >= 0 else ""
        if not key:
            raise ConfigError(f"{name}:{lineno}", "not a 'key = value' line or a [section]")
        value = s[eq + 1:].lstrip(" \t")
        if value.startswith('"'):
            value, why = _unquote(value)
            if why:
                raise ConfigError(f"{name}:{lineno}", f"{section or '?'}.{key}: {why}")
        else:
            for i, ch in enumerate(value):
                if ch in ";#" and (i == 0 or _blank(value[i - 1])):
                    value = value[:i]
                    break
            value = value.strip(" \t\r\n")
        if not section:
            raise ConfigError(f"{name}:{lineno}", f"{key}: keys belong in a [section]")
        yield lineno, section, key, value


def read_text_file(path):
    """The text of a configuration file, refused as the C programs refuse it."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC | os.O_NOCTTY)
    except OSError as e:
        raise ConfigError(path, f"cannot open: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise ConfigError(path, "is a directory, not a configuration file")
        if not stat.S_ISREG(st.st_mode):
            raise ConfigError(path, "not a regular file (a device, FIFO or socket cannot be a "
                                    "configuration)")
        data = b""
        while len(data) <= FILE_MAX:
            chunk = os.read(fd, FILE_MAX + 1 - len(data))
            if not chunk:
                break
            data += chunk
    finally:
        os.close(fd)
    if len(data) > FILE_MAX:
        raise ConfigError(path, f"larger than {FILE_MAX} bytes: not a configuration file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[:e.start].count(b"\n") + 1
        raise ConfigError(f"{path}:{line}", "not UTF-8 text") from None


def read_file(path):
    """Every assignment of an INI file, {(section, key): (value, "file:line")}, without a table:
    another program's file read as it stands (the last of a key repeated wins, as in C)."""
    out = Values()
    out.path = path
    for line, section, key, value in parse_text(path, read_text_file(path)):
        out[(section, key)] = (value, f"{path}:{line}")
    return out


class Values(dict):
    """read_file's result; `path` is the file's."""
    path = "default"


def number(values, section, key, lo=-math.inf, hi=math.inf, integer=False):
    """One number of a `read_file` result, checked: ConfigError against its line otherwise."""
    if (section, key) not in values:
        raise ConfigError(getattr(values, "path", "default"),
                          f"{section}.{key}: missing (the whole file is read, defaults are "
                          "not known here: `pendulumd --check-config` prints a complete one)")
    text, where = values[(section, key)]
    try:
        v = int(text, 10) if integer else float(text)
    except ValueError:
        kind = "an integer" if integer else "a finite number"
        raise ConfigError(where, f"{section}.{key}: '{text}' is not {kind}") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise ConfigError(where, f"{section}.{key}: {text} is outside [{lo:g}, {hi:g}]")
    return v


class Key:
    """One row of a settings table: kind is 'double', 'int', 'bool', 'string' or a tuple of
    names (an enum)."""

    def __init__(self, section, key, kind, default, help, lo=None, hi=None, unit=""):
        self.section, self.key, self.kind = section, key, kind
        self.default, self.help, self.lo, self.hi, self.unit = default, help, lo, hi, unit

    @property
    def name(self):
        return f"{self.section}.{self.key}"

    def parse(self, text):
        """The value of `text`, or raises ValueError with the reason (section.key: ...)."""
        n = self.name
        if self.kind == "double":
            try:
                v = float(text)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise ValueError(f"{n}: '{text}' is not a finite number ({self.unit or 'no unit'})")
            if not self.lo <= v <= self.hi:
                raise ValueError(f"{n}: {v:g}{' ' + self.unit if self.unit else ''} is outside "
                                 f"[{self.lo:g}, {self.hi:g}]")
            return v
        if self.kind == "int":
            try:
                v = int(text, 10)
            except ValueError:
                raise ValueError(f"{n}: '{text}' is not an integer") from None
            if not self.lo <= v <= self.hi:
                raise ValueError(f"{n}: {v} is outside [{self.lo:g}, {self.hi:g}]")
            return v
        if self.kind == "bool":
            t = text.lower()
            if t in ("1", "true", "yes", "on"):
                return True
            if t in ("0", "false", "no", "off"):
                return False
            raise ValueError(f"{n}: '{text}' is not a boolean (true/false, yes/no, on/off, 1/0)")
        if self.kind == "string":
            return text
        if text not in self.kind:
            raise ValueError(f"{n}: '{text}' is not one of: {', '.join(self.kind)}")
        return text

    def format(self, v):
        if self.kind == "bool":
            return "true" if v else "false"
        if self.kind == "double":
            s = "%.15g" % v
            return s if float(s) == v else "%.17g" % v
        return str(v)

    def describe_range(self):
        if self.kind in ("double", "int"):
            return f"[{self.lo:g}, {self.hi:g}]{' ' + self.unit if self.unit else ''}"
        if self.kind == "bool":
            return "true|false"
        if self.kind == "string":
            return "text"
        return "|".join(self.kind)


def _needs_quotes(v):
    if not v:
        return False
    if v[0] == '"' or _blank(v[0]) or _blank(v[-1]):
        return True
    return any(ord(c) < 0x20 or ord(c) == 0x7f or c in ";#\\" for c in v)


def _escape(v):
    out = []
    for c in v:
        if c in '"\\':
            out.append("\\" + c)
        elif c == "\n":
            out.append("\\n")
        elif c == "\t":
            out.append("\\t")
        elif c == "\r":
            out.append("\\r")
        elif ord(c) < 0x20 or ord(c) == 0x7f:
            out.append("\\x%02x" % ord(c))
        else:
            out.append(c)
    return "".join(out)


class Settings:
    """The values of a table after defaults, a file and --set, each with where it came from."""

    def __init__(self, table):
        self._table = table
        self._values = {}
        self._origin = {}
        for k in table.keys:
            self._values[k.name] = k.parse(k.default)
            self._origin[k.name] = None

    def __getitem__(self, name):
        return self._values[name]

    def origin(self, name):
        """"file:line", "--set", or None for a default."""
        return self._origin[name]

    def fail(self, name, reason):
        """A check across keys, reported against the place that set `name`."""
        return ConfigError(self._origin[name] or "default", f"{name}: {reason}")

    def _assign(self, name, text, where):
        k = self._table.by_name[name]
        try:
            self._values[name] = k.parse(text)
        except ValueError as e:
            raise ConfigError(where, str(e)) from None
        self._origin[name] = where

    def write(self):
        """The effective settings as a file that reloads to the same settings."""
        out, section = [], None
        for k in self._table.keys:
            if k.section != section:
                if section is not None:
                    out.append("")
                section = k.section
                out.append(f"[{section}]")
            v = self._values[k.name]
            text = k.format(v)
            if k.kind == "string" and _needs_quotes(text):
                text = '"' + _escape(text) + '"'
            line = f"{k.key} = {text}    ; {k.unit + ', ' if k.unit else ''}{k.help}"
            if self._origin[k.name]:
                line += f" [{_escape(self._origin[k.name])}]"
            out.append(line)
        return "\n".join(out) + "\n"


class Table:
    def __init__(self, keys):
        self.keys = list(keys)
        self.by_name = {k.name: k for k in self.keys}
        self.sections = {k.section for k in self.keys}

    def load(self, path=None, sets=()):
        """Defaults, then the file (if any), then each "section.key=value" of `sets`."""
        s = Settings(self)
        if path:
            for line, section, key, value in parse_text(path, read_text_file(path)):
                where = f"{path}:{line}"
                name = f"{section}.{key}"
                if name not in self.by_name:
                    if section in self.sections:
                        raise ConfigError(where, f"{name}: unknown key")
                    raise ConfigError(where, f"[{section}]: unknown section")
                s._assign(name, value, where)
        for a in sets:
            where = f"--set {a}"
            eq, dot = a.find("="), a.find(".")
            if eq < 0 or dot < 0 or dot > eq:
                raise ConfigError(where, "expected section.key=value")
            name = a[:dot].strip(" \t") + "." + a[dot + 1:eq].strip(" \t")
            if name not in self.by_name:
                raise ConfigError(where, f"{name}: unknown key")
            s._assign(name, a[eq + 1:].strip(" \t"), "--set")
        return s

    def help(self):
        """Every setting, as the C programs list theirs in --help."""
        out, section = [], None
        defaults = Settings(self)
        for k in self.keys:
            if k.section != section:
                section = k.section
                out.append(f"\n[{section}]")
            default = k.format(defaults[k.name]) or '""'
            out.append(f"  {k.key:<22s} {k.help} (default {default}; {k.describe_range()})")
        return "\n".join(out) + "\n"
