#include "pendulum/auth.h"

#include <errno.h>
#include <fcntl.h>
#include <nettle/memops.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

void auth_key_set(struct auth_key *k, const uint8_t *key, size_t len)
{
    hmac_sha256_set_key(&k->keyed, len, key);
    k->on = 1;
}

/* A key named by a path must be this user's alone, as ssh wants a private key; systemd lays a
 * credential out itself (0400 or 0440, owned by root or the service user) and is trusted to. */
static int key_file_private(const char *path, const struct stat *st, char *msg, size_t msglen)
{
    if (st->st_mode & (S_IRWXG | S_IRWXO)) {
        snprintf(msg, msglen, "%s: group or others have access to it (mode %04o): chmod 600 %s",
                 path, (unsigned)(st->st_mode & 07777), path);
        return 0;
    }
    if (st->st_uid != geteuid()) {
        snprintf(msg, msglen, "%s: owned by uid %u, not by this user (uid %u)", path,
                 (unsigned)st->st_uid, (unsigned)geteuid());
        return 0;
    }
    return 1;
}

int auth_key_load(struct auth_key *k, const char *path, char *msg, size_t msglen)
{
    memset(k, 0, sizeof *k);
    if (!path || !path[0]) {
        return 0;
    }
    char full[4096];
    const int credential = !strchr(path, '/');
    if (credential) {
        const char *dir = getenv("CREDENTIALS_DIRECTORY");
        if (!dir || !dir[0]) {
            snprintf(msg, msglen, "'%s' names a systemd credential, but $CREDENTIALS_DIRECTORY "
                     "is not set (LoadCredential= in the unit, or give a path)", path);
            return -1;
        }
        snprintf(full, sizeof full, "%s/%s", dir, path);
        path = full;
    }
    /* O_NONBLOCK: a FIFO in its place is refused below instead of waiting for a writer. */
    int fd = open(path, O_RDONLY | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK);
    if (fd < 0) {
        if (errno == ELOOP) {
            snprintf(msg, msglen, "%s: a symbolic link: name the key file itself", path);
        } else {
            snprintf(msg, msglen, "%s: %s", path, strerror(errno));
        }
        return -1;
    }
    struct stat st;
    static uint8_t key[AUTH_KEY_MAX + 1];
    ssize_t n = -1;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        snprintf(msg, msglen, "%s: not a regular file", path);
    } else if (credential || key_file_private(path, &st, msg, msglen)) {
        n = read(fd, key, sizeof key);
        if (n < 0) {
            snprintf(msg, msglen, "%s: %s", path, strerror(errno));
        } else if (n < AUTH_KEY_MIN || n > AUTH_KEY_MAX) {
            char has[24] = "more";
            if (n <= AUTH_KEY_MAX) {
                snprintf(has, sizeof has, "%d", (int)n);
            }
            snprintf(msg, msglen, "%s: a key is %d to %d bytes, this file has %s", path,
                     AUTH_KEY_MIN, AUTH_KEY_MAX, has);
            n = -1;
        }
    }
    close(fd);
    if (n >= 0) {
        auth_key_set(k, key, (size_t)n);
    }
    memset(key, 0, sizeof key); /* a refused file's bytes too */
    return n >= 0 ? 0 : -1;
}

void auth_hmac_sha256(const uint8_t *key, size_t klen, const uint8_t *msg, size_t len,
                      uint8_t out[AUTH_MAC_LEN])
{
    struct hmac_sha256_ctx c;
    hmac_sha256_set_key(&c, klen, key);
    hmac_sha256_update(&c, len, msg);
    hmac_sha256_digest(&c, AUTH_MAC_LEN, out);
}

static void mac_of(const struct auth_key *k, const uint8_t *buf, size_t len,
                   uint8_t out[AUTH_MAC_LEN])
{
    struct hmac_sha256_ctx c = k->keyed;
    hmac_sha256_update(&c, len, buf);
    hmac_sha256_digest(&c, AUTH_MAC_LEN, out);
}

void auth_sign(const struct auth_key *k, uint8_t *buf, size_t len)
{
    if (!k->on || len < AUTH_MAC_LEN) {
        return;
    }
    mac_of(k, buf, len - AUTH_MAC_LEN, buf + len - AUTH_MAC_LEN);
}

int auth_verify(const struct auth_key *k, const uint8_t *buf, size_t len)
{
    if (!k->on) {
        return 1;
    }
    if (len < AUTH_MAC_LEN) {
        return 0;
    }
    uint8_t mac[AUTH_MAC_LEN];
    mac_of(k, buf, len - AUTH_MAC_LEN, mac);
    return memeql_sec(mac, buf + len - AUTH_MAC_LEN, AUTH_MAC_LEN);
}
