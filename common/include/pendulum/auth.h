/*
 * Optional message authentication (README.md, "One commander"): HMAC-SHA256 under a key shared
 * by the controller side and the plant side, over force commands and samples, for the two-host
 * deployment. Off when no key is configured (auth.key_file empty, the default on loopback).
 *
 * The MAC is the message's last field (force_cmd_t.mac, q8_sample_t.mac, 32 bytes), so it is
 * the encoding's last 32 bytes and covers every byte before it, the type's fingerprint
 * included: a receiver checks the datagram as it came, before decoding it. Replays are caught
 * by the counter (commander.h, replay_check), not here.
 *
 * HMAC-SHA256 is Nettle's (Debian nettle-dev); signing and checking allocate nothing and take
 * a few microseconds, so both may run in the 200 Hz loop.
 */
#ifndef PENDULUM_AUTH_H
#define PENDULUM_AUTH_H

#include <nettle/hmac.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define AUTH_MAC_LEN 32
/* A shorter key is refused at start: 16 random bytes are 128 bits. */
#define AUTH_KEY_MIN 16
#define AUTH_KEY_MAX 4096

struct auth_key {
    int on;                       /* 0: authentication off, sign and verify do nothing */
    struct hmac_sha256_ctx keyed; /* the key set, copied for each message */
};

/**
 * Reads the key: the file's bytes as they are, AUTH_KEY_MIN to AUTH_KEY_MAX of them, from a
 * regular file named by @p path itself (a symbolic link, a FIFO or a directory is refused).
 * A key given as a path must be private, as ssh wants a private key: no permission for group
 * or others (mode & 077 == 0), and owned by the effective user reading it. A @p path without
 * a '/' names a systemd credential (LoadCredential=) in $CREDENTIALS_DIRECTORY, taken as
 * systemd laid it out (0400 or 0440, owned by root or the service user). An empty @p path
 * turns authentication off. The Python side (tools/lib/pendulum_auth.py, load_key) applies
 * the same rules in the same order; tests/common/test_key_rules.py holds the two to it.
 * @return 0, or -1 with the reason in @p msg (the key stays off).
 */
int auth_key_load(struct auth_key *k, const char *path, char *msg, size_t msglen);

/** The key from bytes (tests). @p len >= 1. */
void auth_key_set(struct auth_key *k, const uint8_t *key, size_t len);

/** HMAC-SHA256 of @p msg under @p key (RFC 2104; RFC 4231 has the test vectors). */
void auth_hmac_sha256(const uint8_t *key, size_t klen, const uint8_t *msg, size_t len,
                      uint8_t out[AUTH_MAC_LEN]);

/** Writes the MAC of buf[0, len - 32) into buf's last 32 bytes; nothing when off. */
void auth_sign(const struct auth_key *k, uint8_t *buf, size_t len);

/** 1 when buf's last 32 bytes are the MAC of the bytes before them (compared in constant
 *  time), or when authentication is off; 0 otherwise, and for len < 32. */
int auth_verify(const struct auth_key *k, const uint8_t *buf, size_t len);

#ifdef __cplusplus
}
#endif

#endif
