"""The bus key and signed messages on the Python side, by the same rules as the C programs
(common/include/pendulum/auth.h): HMAC-SHA256 under the shared key over every encoded byte before
the message's last 32, which hold the MAC.

A key file is refused, as the daemon refuses it, when it is not a regular file of 16 to 4096
bytes named itself (a symbolic link is refused), when group or others have any access to it, or
when another user owns it (as ssh refuses a private key). A name without a '/' is a systemd
credential in $CREDENTIALS_DIRECTORY, taken as systemd lays it out.
"""
import errno
import hashlib
import hmac
import os
import stat
import time

MAC_LEN = 32
KEY_MIN = 16
KEY_MAX = 4096


class KeyError_(ValueError):
    """A key that may not be used; the message says why."""


def load_key(path):
    """The key's bytes, or None for an empty path (authentication off). The rules and their
    order are auth_key_load's (common/src/auth.c); tests/common/test_key_rules.py checks that
    both refuse the same files."""
    if not path:
        return None
    credential = "/" not in path
    if credential:
        d = os.environ.get("CREDENTIALS_DIRECTORY")
        if not d:
            raise KeyError_(f"'{path}' names a systemd credential, but $CREDENTIALS_DIRECTORY "
                            "is not set (LoadCredential= in the unit, or give a path)")
        path = os.path.join(d, path)
    try:
        # O_NONBLOCK: a FIFO in the key's place is refused below instead of waited on.
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise KeyError_(f"{path}: a symbolic link: name the key file itself") from None
        raise KeyError_(f"{path}: {e.strerror}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise KeyError_(f"{path}: not a regular file")
        # systemd lays credentials out as it sees fit (0400 or 0440, root's or the service
        # user's): taken as they are, as the C side takes them.
        if not credential:
            if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
                raise KeyError_(f"{path}: group or others have access to it (mode "
                                f"{stat.S_IMODE(st.st_mode):04o}): chmod 600 {path}")
            if st.st_uid != os.geteuid():
                raise KeyError_(f"{path}: owned by uid {st.st_uid}, not by this user "
                                f"(uid {os.geteuid()})")
        data = os.read(fd, KEY_MAX + 1)
    finally:
        os.close(fd)
    if not KEY_MIN <= len(data) <= KEY_MAX:
        raise KeyError_(f"{path}: a key is {KEY_MIN} to {KEY_MAX} bytes, this file has "
                        f"{'more' if len(data) > KEY_MAX else len(data)}")
    return data


def sign(data, key):
    """The encoded message `data` (its last 32 bytes the MAC field) with its MAC written in;
    zero MAC without a key."""
    body = data[:-MAC_LEN]
    mac = hmac.new(key, body, hashlib.sha256).digest() if key else bytes(MAC_LEN)
    return body + mac


def verify(data, key):
    """True when the last 32 bytes are the MAC of those before them (always without a key)."""
    if not key:
        return True
    if len(data) < MAC_LEN:
        return False
    return hmac.compare_digest(hmac.new(key, data[:-MAC_LEN], hashlib.sha256).digest(),
                               data[-MAC_LEN:])


class Source:
    """Who a sender is on the bus: a random id (never 0) and its start, with its own counter."""

    def __init__(self):
        self.id = 0
        while self.id == 0:
            self.id = int.from_bytes(os.urandom(8), "big", signed=True)
        self.start = int(time.time() * 1e6)
        self.seq = 0

    def stamp(self, m):
        """Fills utime, seq, source_id, source_start of a message that has them."""
        m.utime = int(time.time() * 1e6)
        m.seq = self.seq
        self.seq += 1
        m.source_id = self.id
        m.source_start = self.start
        return m


def operator_command(command, key=None, source=None):
    """An encoded operator_cmd_t, stamped by `source` (a new one by default) and signed with
    `key` (None: unsigned, zero MAC)."""
    from pendulum import operator_cmd_t
    m = operator_cmd_t()
    (source or Source()).stamp(m)
    m.command = command
    m.mac = bytes(MAC_LEN)
    return sign(m.encode(), key)


