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

int auth_key_load(struct auth_key *k, const char *path, char *msg, size_t msglen)
{
    memset(k, 0, sizeof *k);
    if (!path || !path[0]) {
        return 0;
    }
    char full[4096];
    if (!strchr(path, '/')) {
        const char *dir = getenv("CREDENTIALS_DIRECTORY");
        if (!dir || !dir[0]) {
            snprintf(msg, msglen, "'%s' names a systemd credential, but $CREDENTIALS_DIRECTORY "
                     "is not set (LoadCredential= in the unit, or give a path)", path);
            return -1;
        }
        snprintf(full, sizeof full, "%s/%s", dir, path);
        path = full;
    }
    int fd = open(path, O_RDONLY | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK);
    if (fd < 0) {
        snprintf(msg, msglen, "%s: %s", path, strerror(errno));
        return -1;
    }
    struct stat st;
    static uint8_t key[AUTH_KEY_MAX + 1];
    ssize_t n = -1;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        snprintf(msg, msglen, "%s: not a regular file", path);
    } else if ((n = read(fd, key, sizeof key)) < AUTH_KEY_MIN || n > AUTH_KEY_MAX) {
        snprintf(msg, msglen, "%s: a key is %d to %d bytes, this file has %s", path,
                 AUTH_KEY_MIN, AUTH_KEY_MAX, n < 0 ? strerror(errno) : n > AUTH_KEY_MAX ? "more"
                                                                                 : "fewer");
        n = -1;
    }
    close(fd);
    if (n < 0) {
        return -1;
    }
    auth_key_set(k, key, (size_t)n);
    memset(key, 0, sizeof key);
    return 0;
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
